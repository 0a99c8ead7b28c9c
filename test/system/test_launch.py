"""The plain-Python launcher (assembler_ros.launch) and the launch scripts.

The Launch tests run stand-in node processes (a tiny module written to tmp_path) so stop
order, escalation and the exit policy are checked without ROS; the script tests start the
real simulated stack (separate processes over DDS, in scripts/test.sh's namespace).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from assembler_ros import launch
from assembler_ros.client import StackClient

ROOT = Path(__file__).resolve().parents[2]
READY = 90.0  # s for the stack to come up on a loaded 2-core machine
FAKE_NODE = textwrap.dedent('''
    """Stand-in node: -p behaviour:=normal|stubborn|crash (after the --ros-args of NodeSpec)."""
    import signal, sys, time
    behaviour = next(a.split(":=")[1] for a in sys.argv if a.startswith("behaviour:="))
    name = next(a.split(":=")[1] for a in sys.argv if a.startswith("name:="))
    if behaviour == "stubborn":
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    print(f"{name} up", flush=True)
    try:
        time.sleep(0.3 if behaviour == "crash" else 60)
        sys.exit(3)
    except KeyboardInterrupt:
        print(f"{name} got SIGINT", flush=True)
''')


@pytest.fixture
def fake(tmp_path, monkeypatch):
    (tmp_path / "fake_node.py").write_text(FAKE_NODE)
    (tmp_path / "params.yaml").write_text("{}\n")
    monkeypatch.setenv("PYTHONPATH", str(tmp_path) + os.pathsep + os.environ.get("PYTHONPATH", ""))

    def specs(**behaviours):
        return [
            launch.NodeSpec(
                name,
                "fake_node",
                tmp_path / "params.yaml",
                (("name", name), ("behaviour", behaviours.get(name, "normal"))),
            )
            for name in ("leg_driver", "state", "planner")
        ]

    return specs


class Lines:
    """A text sink for Launch's relayed output."""

    def __init__(self):
        self.lines, self._lock = [], threading.Lock()

    def write(self, text):
        with self._lock:
            self.lines.append(text)

    def flush(self):
        pass

    @property
    def text(self):
        with self._lock:
            return "".join(self.lines)


def _wait_up(out: Lines, names=("leg_driver", "state", "planner"), timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(f"[{n}] {n} up" in out.text for n in names):
            return
        time.sleep(0.05)
    raise AssertionError(f"not every stand-in came up:\n{out.text}")


def test_the_leg_driver_is_signalled_first_and_the_rest_at_once(fake):
    out = Lines()
    running = launch.Launch(fake(), out=out).start()
    _wait_up(out)
    codes = running.stop()
    assert codes == {"leg_driver": 0, "state": 0, "planner": 0}, out.text
    assert "[launch] stopping: SIGINT to leg_driver, planner, state" in out.text, out.text
    assert (
        "[planner] planner got SIGINT" in out.text
        and "[leg_driver] leg_driver got SIGINT" in out.text
    )


def test_a_hung_planner_does_not_delay_the_leg_drivers_brake(fake):
    """The driver was signalled last: a planner ignoring SIGINT held the brake back 10 s."""
    out = Lines()
    running = launch.Launch(fake(planner="stubborn"), out=out).start()
    _wait_up(out)
    codes = running.stop(timeout=2.0)
    assert codes["leg_driver"] == 0 and codes["planner"] == -signal.SIGTERM, out.text
    assert out.text.index("[launch] leg_driver stopped (exit 0)") < out.text.index(
        "[launch] planner still running 2 s after SIGINT"
    ), out.text


def test_a_node_that_ignores_sigint_gets_sigterm(fake):
    out = Lines()
    running = launch.Launch(fake(state="stubborn"), out=out).start()
    _wait_up(out)
    codes = running.stop(timeout=0.5)
    assert codes["state"] == -signal.SIGTERM and codes["planner"] == 0 and codes["leg_driver"] == 0
    assert "[launch] state still running 0.5 s after SIGINT" in out.text


def test_a_dead_planner_leaves_the_driver_running(fake):
    out = Lines()
    running = launch.Launch(fake(planner="crash"), out=out).start()
    stop = threading.Event()
    threading.Timer(2.0, stop.set).start()
    try:
        running.wait(stop)  # returns only when stop is set: the planner's exit stops nothing
        assert stop.is_set()
        assert "[launch] planner exited with 3; the leg driver runs on" in out.text, out.text
        assert running.exited() == {"planner": 3}
    finally:
        running.stop()


def test_a_dead_leg_driver_stops_the_rest(fake):
    out = Lines()
    running = launch.Launch(fake(leg_driver="crash"), out=out).start()
    stop = threading.Event()
    timer = threading.Timer(20.0, stop.set)
    timer.start()
    try:
        running.wait(stop)
        assert not stop.is_set(), "wait() should return when the leg driver exits"
        assert "[launch] leg_driver exited with 3: stopping the rest" in out.text
    finally:
        timer.cancel()
        codes = running.stop()
    assert codes == {"leg_driver": 3, "state": 0, "planner": 0}


def test_stack_variants_and_bad_arguments(tmp_path):
    config = launch.packaged_config_dir()
    sim = {s.name: s for s in launch.stack("sim", config)}
    assert dict(sim["leg_driver"].overrides) == {
        "interface": "virtual",
        "channel": "assembler",
        "simulate": "true",
    }
    hardware = {s.name: s for s in launch.stack("hardware", config, channel="can1")}
    assert dict(hardware["leg_driver"].overrides) == {
        "interface": "socketcan",
        "channel": "can1",
        "simulate": "false",
    }
    robot = launch.stack("sim", config, assembler_config=tmp_path / "robot.yaml")
    assert all(("assembler_config", str(tmp_path / "robot.yaml")) in s.overrides for s in robot)
    assert hardware["planner"].command()[-2:] == ["--params-file", str(config / "planner.yaml")]
    with pytest.raises(ValueError, match="variant must be 'sim' or 'hardware'"):
        launch.stack("gazebo", config)
    with pytest.raises(FileNotFoundError, match="leg_driver.yaml not found"):
        launch.stack("sim", tmp_path)


def test_a_missing_parameter_file_is_a_clear_error(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "launch" / "sim.py"), "--config-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "leg_driver.yaml not found" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_ctrl_c_on_the_launch_script_stops_every_node_and_holds_the_legs(tmp_path):
    log = tmp_path / "launch.log"
    with log.open("w") as out:
        script = subprocess.Popen(
            [sys.executable, str(ROOT / "launch" / "sim.py")],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        try:
            with StackClient("ctrl_c_client") as client:
                client.wait_ready(READY)
                assert client.enable(True).startswith("enabled"), log.read_text()
            script.send_signal(signal.SIGINT)
            assert script.wait(60.0) == 0, log.read_text()
        finally:
            if script.poll() is None:
                script.kill()
                script.wait()
    text = log.read_text()
    for name in ("planner", "state", "leg_driver"):
        assert f"[launch] {name} stopped (exit 0)" in text, text
    assert "leg_driver: safe stop from hold: at rest, actuators disabled" in text, text
    assert "[launch] stopping: SIGINT to leg_driver, planner, state" in text, text


MASS_TOL = 0.05  # kg: the identified payload against the simulated one


def run_main_job(tmp_path, *argv, timeout=300):
    """README command 1's job, its output to ``tmp_path``."""
    return subprocess.run(
        [sys.executable, "-m", "assembler_ros.main_job", *argv, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def main_job_says(tmp_path, argv, lines):
    """The main job's stdout after a run that exits 0 and prints every one of ``lines``."""
    out = run_main_job(tmp_path, *argv)
    assert out.returncode == 0, out.stdout + out.stderr + (tmp_path / "nodes.log").read_text()
    for line in lines:
        assert line in out.stdout, out.stdout
    return out.stdout


@pytest.mark.ros
@pytest.mark.slow
def test_the_main_job_moves_the_simulated_robot_to_the_goal(tmp_path):
    # README command 1, on a goal a few seconds from rest (the default bent-over one takes ~25 s)
    main_job_says(
        tmp_path,
        ["--goal", "0.06", "-0.04", "1.98", "0.12", "-0.08", "0.05"],
        (
            "[2/5] plan_pose: optimal",
            "[4/5] trajectory: accepted as goal",
            "execution: SUCCEEDED",
            "GOAL REACHED",
            "stack stopped: leg_driver exit 0, state exit 0, planner exit 0",
            "safe stop from hold",
        ),
    )
    assert (tmp_path / "forces.png").stat().st_size > 10_000


@pytest.mark.ros
@pytest.mark.slow
def test_the_main_job_survives_a_leg_that_fails_mid_motion(tmp_path):
    # sp1_leg3 sticks 2 s into an ~8 s motion: safe stop, locked where it stands, re-planned
    goal = ("0.12", "-0.08", "1.95", "0.24", "-0.16", "0.1")
    main_job_says(
        tmp_path,
        ["--goal", *goal, "--fail-leg", "sp1_leg3", "--at", "2.0"],
        (
            "fault injection: the simulator sticks sp1_leg3",
            "operator: lock sp1_leg3 where it stands: held at",
            "the locked sp1_leg3 report fault",
            "execution: SUCCEEDED",
            "sp1_leg3 failed at 2 s and was locked at",
            "GOAL REACHED",
        ),
    )
    assert (tmp_path / "leg_failure.png").stat().st_size > 10_000


@pytest.mark.ros
@pytest.mark.slow
def test_the_main_job_identifies_an_unknown_payload_before_the_task(tmp_path):
    # the simulated robot carries 8 kg, every node is configured with 5 kg
    goal = ("0.06", "-0.04", "1.98", "0.12", "-0.08", "0.05")
    text = main_job_says(
        tmp_path,
        ["--goal", *goal, "--unknown-payload", "8"],
        (
            "the simulated robot carries 8 kg",
            "load-cell monitor: WARN",
            "planner and state node now use the measured payload",
            "execution: SUCCEEDED",
            "GOAL REACHED",
        ),
    )
    estimated = float(re.search(r"payload: estimated ([0-9.]+) kg, true 8.000 kg", text)[1])
    assert abs(estimated - 8.0) <= MASS_TOL, text
    assert (tmp_path / "joint_states.jsonl").stat().st_size > 10_000


def test_the_main_job_refuses_a_bad_failure_request(tmp_path):
    for argv, words in (
        (["--fail-leg", "sp9_leg0"], "unknown leg"),
        (["--fail-leg", "sp1_leg3", "--at", "nan"], "--at needs"),
        (["--unknown-payload", "-2"], "--unknown-payload needs"),
        (["--unknown-payload", "inf"], "--unknown-payload needs"),
    ):
        out = run_main_job(tmp_path, *argv, timeout=60)
        assert out.returncode == 2 and words in out.stderr, out.stderr
