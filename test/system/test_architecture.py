"""The package's layering, read from the source with ``ast``: which part may import which,
no import cycle between modules, and the pure core free of ROS, CAN and (outside the
optimisers) CasADi. Function-level imports count: a lazy import is still a dependency."""

import ast
import graphlib
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "assembler_ros"

#: part -> the parts it may import (a part: a subpackage, or a top-level module).
ALLOWED = {
    "core": {"core"},
    "can": {"core", "can"},
    "driver": {"core", "can", "driver"},
    "sim": {"core", "can", "sim"},
    "batch": {"core"},
    "plotting": {"core"},
    "launch": {"core"},
    "rom": {"core", "batch"},
    "nodes": {"core", "can", "driver", "sim", "nodes"},
    "client": {"core", "nodes"},
    "bench": {
        "core",
        "can",
        "driver",
        "sim",
        "batch",
        "launch",
        "nodes",
        "client",
        "plotting",
        "bench",
    },
    "cli": {"core", "batch", "plotting", "rom", "bench"},
    "main_job": {"core", "can", "launch", "nodes", "client", "plotting", "cli"},
}
ROS = (
    "rclpy",
    "rcl_interfaces",
    "builtin_interfaces",
    "std_msgs",
    "std_srvs",
    "sensor_msgs",
    "geometry_msgs",
    "trajectory_msgs",
    "diagnostic_msgs",
    "visualization_msgs",
    "action_msgs",
    "lifecycle_msgs",
)
CAN = ("can", "cantools")
#: core modules that may use CasADi (the optimisers); the rest of the core is numpy.
OPTIMISERS = {
    "_casadi",
    "symbolic",
    "formulation",
    "opt",
    "opt_literal",
    "multistart",
    "fk_n1",
    "trust_region",
    "compiled",  # generates and loads the optimisers' compiled NLP libraries (symbolic.ipopt)
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every absolute module a file imports (``from pkg import mod`` names mod when it is one)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            assert node.level == 0, f"{path}: relative import of {node.module}"
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in MODULES else node.module)
    return found


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
GRAPH = {m: imports(p) for m, p in MODULES.items()}


def part(module: str) -> str:
    """The part a module belongs to ("" for the package's own __init__)."""
    return module.split(".")[1] if "." in module else ""


def test_the_walk_sees_the_package():
    assert {"assembler_ros.core.opt", "assembler_ros.driver.control", "assembler_ros.cli"} <= set(
        MODULES
    )
    assert "assembler_ros.core.formulation" in GRAPH["assembler_ros.core.opt"]
    assert {part(m) for m in MODULES if m != "assembler_ros"} == set(ALLOWED)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "assembler_ros"))
def test_each_module_imports_only_its_own_and_lower_parts(module):
    mine = {t for t in GRAPH[module] if t.startswith("assembler_ros.")}
    wrong = sorted(t for t in mine if part(t) not in ALLOWED[part(module)])
    assert not wrong, (
        f"{module} ({part(module)}) may import only {sorted(ALLOWED[part(module)])}: {wrong}"
    )


def test_no_import_cycle():
    internal = {m: {t for t in ts if t in MODULES and t != m} for m, ts in GRAPH.items()}
    try:
        list(graphlib.TopologicalSorter(internal).static_order())
    except graphlib.CycleError as e:
        pytest.fail(f"import cycle: {' -> '.join(e.args[1])}")


def test_the_core_and_the_hardware_side_never_reach_ros():
    for module, targets in GRAPH.items():
        if part(module) in {"core", "can", "driver", "sim", "batch", "rom", "plotting"}:
            ros = sorted(t for t in targets if t.split(".")[0] in ROS)
            assert not ros, f"{module} imports ROS: {ros}"


def test_the_core_is_free_of_can_and_casadi_outside_the_optimisers():
    for module, targets in GRAPH.items():
        if part(module) != "core":
            continue
        roots = {t.split(".")[0] for t in targets}
        assert not roots & set(CAN), f"{module} imports CAN: {sorted(roots & set(CAN))}"
        if module.split(".")[-1] not in OPTIMISERS:
            casadi = sorted(
                t
                for t in targets
                if t.split(".")[0] == "casadi" or t == "assembler_ros.core._casadi"
            )
            assert not casadi, f"{module} imports CasADi ({casadi}); only {sorted(OPTIMISERS)} may"


def test_the_fk_only_state_node_does_not_load_the_optimisers():
    # a fresh interpreter: this process has imported everything already
    code = (
        "import sys, assembler_ros.nodes.state; "
        "print(sorted(m for m in sys.modules if 'casadi' in m))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"the state node loads CasADi: {out.stdout.strip()}"


def test_the_collision_library_is_core_collision_s_alone():
    """coal (and its eigenpy) only in core.collision; everything else reaches it through that
    module, and only when a scene is used (the planner imports it lazily)."""
    for module, targets in GRAPH.items():
        roots = {t.split(".")[0] for t in targets}
        if module != "assembler_ros.core.collision":
            assert not roots & {"coal", "eigenpy"}, f"{module} imports the collision library"
    code = "import sys, assembler_ros.core.planner; print('coal' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stdout + out.stderr
