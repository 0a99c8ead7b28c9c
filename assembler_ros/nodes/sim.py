"""``assembler_sim``: the leg-bus simulator as its own ROS 2 node / process.

Serves the 24 simulated actuators and load cells (``sim.simulator``) on a python-can bus
shared with the driver's process: ``interface:=ipc`` (``sim.ipc_bus``) or SocketCAN
``vcan0`` (``interface:=socketcan channel:=vcan0``); ``leg_driver``'s ``simulate``
parameter starts one without ROS (``sim.process``). Parameters (msg_docs/simulator.md):
the actuator limits, load-cell noise and offsets, the heartbeat timeout, the payload the
simulated robot really carries (``payload_mass`` kg, ``payload_point`` m), and the fault
injections, which take effect when set at run time:
``silenced_feedback``, ``silenced_load_cells``, ``stuck_legs`` with ``stuck_fault``,
``spiked_legs`` with ``spike_force`` (N), ``frozen_load_cells``, ``dead_load_cells``,
``drifting_load_cells`` with ``drift_rate`` (N/s), an external force
(``external_force_plate``, ``external_force`` N, ``external_force_point`` m),
``drop_rate``; and, fixed at start, a jam at a given sim time (``stick_at_legs``,
``stick_at_time`` s, ``stick_at_fault``). Error frames are injected through the Python API.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import can
import numpy as np
from rcl_interfaces.msg import SetParametersResult

from assembler_ros.can.legs import NUM_LEGS, NUM_SPS
from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import ConfigError, load_config
from assembler_ros.core.parameters import Param, Rule, Table, integer, number
from assembler_ros.nodes.common import run_node
from assembler_ros.nodes.parameters import ASSEMBLER_CONFIG, PAYLOAD_PARAMETERS, ParameterNode
from assembler_ros.sim.simulator import FAULT_NAMES, SimConfig, Simulator, StuckLeg, fault_named

_LEG_INDICES = Rule(
    f"leg indices lie in 0..{NUM_LEGS - 1}", lambda v: all(0 <= k < NUM_LEGS for k in (v or []))
)
_PER_LEG = Rule(
    f"expected {NUM_LEGS} values or none",
    lambda v: not v or len(v) == NUM_LEGS,
    form="{name}: {text}",
)
_VECTOR = Rule(
    "expected 3 finite numbers", lambda v: finite_array(v, (3,)) is not None, form="{name}: {text}"
)
_FINITE = number("must be a finite number", form="{name} {text}, got {value!r}")
FAULT_NAME = Rule(
    "one of " + ", ".join(repr(n) for n in FAULT_NAMES) + " ('' and 'none': no fault)",
    lambda v: v in FAULT_NAMES,
    form="{name}: unknown fault {value!r}, expected {text}",
)


def carried_payload(prefix: str = "") -> Table:
    """``<prefix>payload_mass`` and ``<prefix>payload_point``: the payload the simulated robot
    really carries (SimConfig's), fixed at start. The planner's and the state node's payload
    entries (their rules, the description's defaults), renamed: they may not know it."""
    return Table(
        dataclasses.replace(
            PAYLOAD_PARAMETERS["payload.mass"],
            name=f"{prefix}payload_mass",
            description="payload the simulated robot really carries, weighed by its load cells",
            read_only=True,
        ),
        dataclasses.replace(
            PAYLOAD_PARAMETERS["payload.point"],
            name=f"{prefix}payload_point",
            description="where that payload acts, end-effector frame",
            read_only=True,
        ),
    )


#: The node's parameters: SimConfig's fields and the bus, fixed at start (read_only); the
#: fault injections, applied when set.
PARAMETERS = Table(
    Param(
        "interface",
        "string",
        "virtual",
        "-",
        "python-can interface of the bus shared with the driver (ipc, "
        "or socketcan with a vcan channel)",
        read_only=True,
    ),
    Param("channel", "string", "assembler", "-", "python-can channel", read_only=True),
    ASSEMBLER_CONFIG,
    Param(
        "velocity_max",
        "double",
        SimConfig.velocity_max,
        "m/s",
        "actuator speed limit (finite, > 0; meant to be "
        "at least the driver's 0.025 so it can follow)",
        read_only=True,
    ),
    Param(
        "acceleration_max",
        "double",
        SimConfig.acceleration_max,
        "m/s^2",
        "actuator acceleration limit (finite, > 0), also the quick-stop deceleration",
        read_only=True,
    ),
    Param(
        "force_noise_std",
        "double",
        SimConfig.force_noise_std,
        "N",
        "standard deviation of each reading's noise (finite, >= 0)",
        read_only=True,
    ),
    Param(
        "force_offsets",
        "double[24]",
        None,
        "N",
        "fixed per-leg load-cell offset; unset: zeros",
        _PER_LEG,
        read_only=True,
    ),
    Param(
        "heartbeat_timeout",
        "double",
        SimConfig.heartbeat_timeout,
        "s",
        "no valid heartbeat for this long: quick stop (finite, > 0)",
        read_only=True,
    ),
    Param(
        "initial_lengths",
        "double[24]",
        None,
        "m",
        "start lengths; unset: the rest pose",
        _PER_LEG,
        read_only=True,
    ),
    Param(
        "seed", "int", SimConfig.seed, "-", "seed of the noise and drop generator", read_only=True
    ),
    *carried_payload(),
    Param(
        "silenced_feedback",
        "int[]",
        None,
        "-",
        "legs whose ActuatorFeedback frame is not sent",
        _LEG_INDICES,
    ),
    Param(
        "silenced_load_cells",
        "int[]",
        None,
        "-",
        "legs whose LoadCell frame is not sent",
        _LEG_INDICES,
    ),
    Param(
        "stuck_legs",
        "int[]",
        None,
        "-",
        "actuators stopped dead, whatever they are told",
        _LEG_INDICES,
    ),
    Param(
        "stuck_fault",
        "string",
        "",
        "-",
        "the fault the stuck_legs report while stuck ('': none, they do not notice)",
        FAULT_NAME,
    ),
    Param(
        "stick_at_legs",
        "int[]",
        None,
        "-",
        "actuators that stick at stick_at_time s of sim time (since the start)",
        _LEG_INDICES,
        read_only=True,
    ),
    Param(
        "stick_at_time",
        "double",
        0.0,
        "s",
        "sim time (s since the start) at which the stick_at_legs stick",
        number("must be a finite number >= 0", low=0, form="{name} {text}, got {value!r}"),
        read_only=True,
    ),
    Param(
        "stick_at_fault",
        "string",
        "",
        "-",
        "the fault the stick_at_legs report once stuck ('': none)",
        FAULT_NAME,
        read_only=True,
    ),
    Param(
        "spiked_legs",
        "int[]",
        None,
        "-",
        "load cells whose readings get spike_force added",
        _LEG_INDICES,
    ),
    Param("spike_force", "double", 0.0, "N", "added to the spiked_legs' readings", _FINITE),
    Param(
        "frozen_load_cells",
        "int[]",
        None,
        "-",
        "load cells that keep sending their last reading (a stuck sensor)",
        _LEG_INDICES,
    ),
    Param(
        "dead_load_cells",
        "int[]",
        None,
        "-",
        "load cells that read 0 N, their frames still sent (a dead sensor)",
        _LEG_INDICES,
    ),
    Param(
        "drifting_load_cells",
        "int[]",
        None,
        "-",
        "load cells whose readings drift by drift_rate",
        _LEG_INDICES,
    ),
    Param("drift_rate", "double", 0.0, "N/s", "the drifting_load_cells' drift", _FINITE),
    Param(
        "external_force_plate",
        "int",
        0,
        "-",
        f"plate 1..{NUM_SPS} ({NUM_SPS}: the end effector) pushed by external_force; 0: none",
        integer(f"0 (none) or a plate 1..{NUM_SPS}", 0, NUM_SPS),
    ),
    Param(
        "external_force",
        "double[3]",
        [0.0, 0.0, 0.0],
        "N",
        "the external force on external_force_plate, base frame",
        _VECTOR,
    ),
    Param(
        "external_force_point",
        "double[3]",
        [0.0, 0.0, 0.0],
        "m",
        "where external_force acts, in the plate's frame",
        _VECTOR,
    ),
    Param(
        "drop_rate",
        "double",
        0.0,
        "-",
        "probability of dropping each frame the devices send or receive",
        number("must lie in [0, 1]", low=0, high=1, form="{name} {text}, got {value!r}"),
    ),
)
_FAULTS = tuple(p.name for p in PARAMETERS if not p.read_only)


class SimNode(ParameterNode):
    """Owns a :class:`Simulator` on the bus its parameters name."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("assembler_sim", **node_kwargs)
        self.sim: Simulator | None = None
        self._stuck: set[int] = set()  # the legs stuck_legs stuck
        self._drifting: tuple[set[int], float] = (set(), 0.0)  # legs drifting, at what rate
        self._pushed = 0  # the plate external_force pushes (0: none)
        self.add_on_set_parameters_callback(self._on_set)
        # the description first: the payload's defaults are its payload
        v = self.declare_table(Table(ASSEMBLER_CONFIG))
        assembler = load_config(v["assembler_config"] or None)
        v |= self.declare_table(
            Table(*(p for p in PARAMETERS if p.name != ASSEMBLER_CONFIG.name)), assembler
        )
        config = SimConfig(
            v["velocity_max"],
            v["acceleration_max"],
            v["force_noise_std"],
            np.array(v["force_offsets"]) if v["force_offsets"] else None,
            v["heartbeat_timeout"],
            np.array(v["initial_lengths"]) if v["initial_lengths"] else None,
            v["seed"],
            stuck_schedule=tuple(
                StuckLeg(k, v["stick_at_time"], fault_named(v["stick_at_fault"]))
                for k in sorted(set(v["stick_at_legs"] or []))
            ),
            payload_mass=v["payload_mass"],
            payload_point=np.array(v["payload_point"]),
        )
        self.sim = Simulator.open(v["interface"], v["channel"], assembler, config).start()
        self._apply({n: v[n] for n in _FAULTS})
        self.get_logger().info(
            f"simulating 24 actuators and load cells on {v['interface']}:{v['channel']}"
        )

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        fixed = PARAMETERS.restart_only(changes) if self.sim is not None else []
        if fixed:
            return SetParametersResult(
                successful=False, reason=f"{fixed[0]}: fixed at start, restart the node"
            )
        try:
            PARAMETERS.check(changes)
        except ConfigError as e:
            return SetParametersResult(successful=False, reason=str(e))
        if self.sim is not None:
            try:
                self._apply({n: v for n, v in changes.items() if n in _FAULTS})
            except ValueError as e:  # the simulator's own refusal, should a rule miss one
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply(self, faults: dict) -> None:
        sim = self.sim
        assert sim is not None  # called once the simulator runs
        everyone = range(NUM_LEGS)

        def value(name: str) -> Any:  # the value being set, else the current one
            return faults[name] if name in faults else self.parameter_value(name)

        for name, inject in (
            ("silenced_feedback", sim.silence_feedback),
            ("silenced_load_cells", sim.silence_load_cells),
            ("frozen_load_cells", sim.freeze_load_cells),
            ("dead_load_cells", sim.kill_load_cells),
        ):
            if name in faults:
                legs = set(faults[name] or [])
                inject([k for k in everyone if k not in legs], False)
                inject(sorted(legs), True)
        if "stuck_legs" in faults or "stuck_fault" in faults:
            # only the legs this parameter stuck are freed: a scheduled jam stays
            stuck = set(value("stuck_legs") or [])
            fault = fault_named(value("stuck_fault"))
            sim.stick(sorted(self._stuck - stuck), False)
            sim.stick(sorted(stuck), True, fault)
            self._stuck = stuck
        if "spiked_legs" in faults or "spike_force" in faults:
            sim.spike_load_cell(list(everyone), 0.0)
            sim.spike_load_cell(list(value("spiked_legs") or []), value("spike_force"))
        if "drifting_load_cells" in faults or "drift_rate" in faults:
            legs, rate = set(value("drifting_load_cells") or []), value("drift_rate")
            was, old_rate = self._drifting
            sim.drift_load_cells(sorted(set(everyone) - legs), 0.0)
            # a leg that drifts on at the same rate keeps its drift so far
            sim.drift_load_cells(sorted(legs if rate != old_rate else legs - was), rate)
            self._drifting = (legs, rate)
        if {"external_force_plate", "external_force", "external_force_point"} & set(faults):
            plate = value("external_force_plate")
            if self._pushed and self._pushed != plate:
                sim.apply_external_force(self._pushed, (0.0, 0.0, 0.0))
            if plate:
                sim.apply_external_force(
                    plate, value("external_force"), value("external_force_point")
                )
            self._pushed = plate
        if "drop_rate" in faults:
            sim.set_drop_rate(faults["drop_rate"])

    def shutdown(self) -> None:
        if self.sim is not None:
            self.sim.close()


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, "assembler_sim", args, threads=1, errors=(ValueError, can.CanError))


if __name__ == "__main__":
    sys.exit(main())
