"""``assembler_sim``: the leg-bus simulator as its own ROS 2 node / process.

Serves the 24 simulated actuators and load cells (``sim.simulator``) on a python-can bus
shared with the driver's process: ``interface:=ipc`` (``sim.ipc_bus``) or SocketCAN
``vcan0`` (``interface:=socketcan channel:=vcan0``); ``leg_driver``'s ``simulate``
parameter starts one without ROS (``sim.process``). Parameters (msg_docs/simulator.md):
the actuator limits, load-cell noise and offsets, the heartbeat timeout, and the fault
injections, which take effect when set at run time:
``silenced_feedback``, ``silenced_load_cells``, ``stuck_legs``, ``spiked_legs`` with
``spike_force`` (N), ``drop_rate``. Error frames are injected through the Python API.
"""

from __future__ import annotations

import sys

import can
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from assembler_ros.can.legs import NUM_LEGS
from assembler_ros.core.config import load_config
from assembler_ros.nodes.common import run_node
from assembler_ros.sim.simulator import SimConfig, Simulator

SETTINGS = {  # parameter -> default; fixed at start
    "interface": "virtual",
    "channel": "assembler",
    "assembler_config": "",
    "velocity_max": SimConfig.velocity_max,
    "acceleration_max": SimConfig.acceleration_max,
    "force_noise_std": SimConfig.force_noise_std,
    "heartbeat_timeout": SimConfig.heartbeat_timeout,
    "seed": SimConfig.seed,
}
LEG_LISTS = ("force_offsets", "initial_lengths", "silenced_feedback", "silenced_load_cells", "stuck_legs",
             "spiked_legs")
FAULTS = {"spike_force": 0.0, "drop_rate": 0.0}  # plus the leg lists from silenced_feedback on


class SimNode(Node):
    """Owns a :class:`Simulator` on the bus its parameters name."""

    def __init__(self, **node_kwargs):
        super().__init__("assembler_sim", **node_kwargs)
        self.sim: Simulator | None = None
        self.add_on_set_parameters_callback(self._on_set)
        self.declare_parameters("", list(SETTINGS.items()) + list(FAULTS.items()))
        self.declare_parameters("", [("force_offsets", Parameter.Type.DOUBLE_ARRAY),
                                     ("initial_lengths", Parameter.Type.DOUBLE_ARRAY)]
                                + [(n, Parameter.Type.INTEGER_ARRAY) for n in LEG_LISTS[2:]])
        v = {n: self._value(n) for n in list(SETTINGS) + list(FAULTS) + list(LEG_LISTS)}
        assembler = load_config(v["assembler_config"] or None)
        config = SimConfig(v["velocity_max"], v["acceleration_max"], v["force_noise_std"],
                           np.array(v["force_offsets"]) if v["force_offsets"] else None, v["heartbeat_timeout"],
                           np.array(v["initial_lengths"]) if v["initial_lengths"] else None, v["seed"])
        self.sim = Simulator.open(v["interface"], v["channel"], assembler, config).start()
        self._apply({n: v[n] for n in list(FAULTS) + list(LEG_LISTS[2:])})
        self.get_logger().info(f"simulating 24 actuators and load cells on {v['interface']}:{v['channel']}")

    def _value(self, name: str):
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:  # a list parameter nobody set: empty
            return []

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        for name, value in changes.items():
            if self.sim is not None and (name in SETTINGS or name in LEG_LISTS[:2]):
                return SetParametersResult(successful=False, reason=f"{name}: fixed at start, restart the node")
            if name in LEG_LISTS[2:] and any(not 0 <= k < NUM_LEGS for k in (value or [])):
                return SetParametersResult(successful=False, reason=f"{name}: leg indices lie in 0..23, got {value}")
            if name in ("force_offsets", "initial_lengths") and value and len(value) != NUM_LEGS:
                return SetParametersResult(successful=False, reason=f"{name}: expected {NUM_LEGS} values or none")
            if name == "drop_rate" and not 0.0 <= value <= 1.0:
                return SetParametersResult(successful=False, reason=f"drop_rate must lie in [0, 1], got {value}")
        if self.sim is not None:
            self._apply({n: v for n, v in changes.items() if n in FAULTS or n in LEG_LISTS[2:]})
        return SetParametersResult(successful=True)

    def _apply(self, faults: dict) -> None:
        everyone = range(NUM_LEGS)
        for name, inject in (("silenced_feedback", self.sim.silence_feedback),
                             ("silenced_load_cells", self.sim.silence_load_cells), ("stuck_legs", self.sim.stick)):
            if name in faults:
                legs = set(faults[name] or [])
                inject([k for k in everyone if k not in legs], False)
                inject(sorted(legs), True)
        if "spiked_legs" in faults or "spike_force" in faults:
            legs = faults.get("spiked_legs", self._value("spiked_legs")) or []
            force = faults.get("spike_force", self._value("spike_force"))
            self.sim.spike_load_cell(list(everyone), 0.0)
            self.sim.spike_load_cell(list(legs), force)
        if "drop_rate" in faults:
            self.sim.set_drop_rate(faults["drop_rate"])

    def shutdown(self) -> None:
        if self.sim is not None:
            self.sim.close()


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, "assembler_sim", args, threads=1, errors=(ValueError, can.CanError))


if __name__ == "__main__":
    sys.exit(main())
