"""Packaging checks: package.xml, setup.py, a real colcon build, the CLI.

These prove that the repo is a valid ROS 2 ament_python package and that
the `assembler` console script installs where `ros2 run` looks for it.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = "assembler_ros"
VENV_BIN = Path(sys.executable).parent
# setup.py's console scripts: the CLIs and the four nodes (``ros2 run assembler_ros <name>``)
EXECUTABLES = ("assembler", "leg_driver", "planner", "state", "assembler_sim", "assembler_client")

# What the nodes import at top level, plus the Python libraries the core
# uses; each must be declared so rosdep installs it on an apt ROS machine.
REQUIRED_EXEC_DEPENDS = {
    "rclpy",
    "std_msgs",
    "std_srvs",
    "geometry_msgs",
    "sensor_msgs",
    "trajectory_msgs",
    "nav_msgs",
    "visualization_msgs",
    "diagnostic_msgs",
    "action_msgs",
    "python3-numpy",
    "python3-scipy",
    "python3-yaml",
    "python3-can",
    "python3-tqdm",
    "python3-matplotlib",
    "casadi-pip",
    "python3-cantools-pip",
    "coal-pip",
    "python3-dask",
    "python3-distributed",
}
REQUIRED_TEST_DEPENDS = {"python3-pytest", "python3-hypothesis", "python3-catkin-pkg"}

# Copied into the colcon workspace: what a source checkout of the package
# is, minus the dev-only files (.venv, test/, scripts/).
SOURCE_ITEMS = (
    "package.xml",
    "setup.py",
    "setup.cfg",
    "resource",
    PKG,
    "config",
    "msg_docs",
    "launch",
)


def _tail(text, lines=60):
    return "\n".join((text or "").splitlines()[-lines:])


@pytest.fixture(scope="module")
def package():
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(ROOT / "package.xml"))
    pkg.validate()  # raises InvalidPackage with the reason
    return pkg


def test_package_xml_validates(package):
    assert package.name == PKG
    assert package.package_format == 3
    assert [e.content for e in package.exports if e.tagname == "build_type"] == ["ament_python"]


def test_package_xml_matches_setup_py(package):
    out = subprocess.run(
        [sys.executable, "setup.py", "--name", "--version"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    name, version = out.stdout.split()[-2:]
    assert (name, version) == (package.name, package.version)


def test_package_xml_declares_dependencies(package):
    exec_deps = {d.name for d in package.exec_depends}
    test_deps = {d.name for d in package.test_depends}
    assert REQUIRED_EXEC_DEPENDS - exec_deps == set(), "missing <exec_depend>"
    assert REQUIRED_TEST_DEPENDS - test_deps == set(), "missing <test_depend>"


@pytest.mark.slow
def test_colcon_build_installs_ros_layout(tmp_path):
    pytest.importorskip(
        "colcon_core", reason="colcon not installed (pip install -r requirements.txt)"
    )
    colcon = shutil.which("colcon", path=str(VENV_BIN)) or shutil.which("colcon")
    assert colcon, "colcon_core is importable but no colcon executable found"

    src = tmp_path / "ws" / "src" / PKG
    src.mkdir(parents=True)
    for item in SOURCE_ITEMS:
        path = ROOT / item
        if path.is_dir():
            shutil.copytree(
                path, src / item, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
            )
        elif path.exists():
            shutil.copy2(path, src / item)

    ws = tmp_path / "ws"
    env = dict(os.environ)
    # The venv's python (with setuptools) must be the one colcon runs
    # setup.py with; keep colcon's logs and user config inside tmp_path.
    env["PATH"] = str(VENV_BIN) + os.pathsep + env.get("PATH", "")
    env["COLCON_HOME"] = str(tmp_path / "colcon_home")
    env["COLCON_LOG_PATH"] = str(tmp_path / "log")
    for var in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env.pop(var, None)
    out = subprocess.run(
        [
            colcon,
            "build",
            "--base-paths",
            "src",
            "--build-base",
            "build",
            "--install-base",
            "install",
            "--merge-install",
            "--event-handlers",
            "console_cohesion+",
            "desktop_notification-",
        ],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, (
        f"colcon build failed ({out.returncode})\n--- stdout ---\n{_tail(out.stdout)}"
        f"\n--- stderr ---\n{_tail(out.stderr)}"
    )

    install = ws / "install"
    for name in EXECUTABLES:
        exe = install / "lib" / PKG / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing or not executable"
    script = install / "lib" / PKG / "assembler"
    for rel in (
        f"share/{PKG}/package.xml",
        *(f"share/{PKG}/config/{n}.yaml" for n in ("assembler", "leg_driver", "planner", "state")),
        f"share/{PKG}/config/assembler_can.dbc",
        f"share/{PKG}/launch/sim.py",
        f"share/{PKG}/launch/hardware.py",
        f"share/{PKG}/msg_docs/README.md",
        f"share/ament_index/resource_index/packages/{PKG}",
    ):
        assert (install / rel).is_file(), f"install/{rel} missing"

    # The installed package (not the editable one in .venv) must import;
    # cwd=tmp_path so `-c` does not put the repo root on sys.path.
    site = (
        install
        / "lib"
        / f"python{sys.version_info.major}.{sys.version_info.minor}"
        / "site-packages"
    )
    probe = subprocess.run(
        [sys.executable, "-c", f"import {PKG}; print({PKG}.__file__)"],
        cwd=tmp_path,
        env=dict(env, PYTHONPATH=str(site)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert probe.returncode == 0, probe.stderr
    assert Path(probe.stdout.strip()).is_relative_to(site), probe.stdout

    # The installed script finds its config under share/ (as after sourcing setup.bash).
    demo = subprocess.run(
        [str(script), "demo"],
        cwd=tmp_path,
        env=dict(env, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(install)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert demo.returncode == 0, demo.stderr
    assert "max |force|: 104.22 N" in demo.stdout


def test_console_script_help():
    script = VENV_BIN / "assembler"
    assert script.exists(), f"{script} missing: run `source scripts/env.sh` first"
    out = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f"stdout:\n{_tail(out.stdout)}\nstderr:\n{_tail(out.stderr)}"
    assert "usage" in out.stdout.lower()
