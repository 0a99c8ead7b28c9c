"""The Assembler description: geometry, limits, masses, payload and gravity.

Loaded from a ROS 2 parameter file (``config/assembler.yaml``, section
``/**: ros__parameters: assembler: ...``) so nodes and offline tools share one
source. Everything here is SI (m, kg, N, rad, m/s^2); the file's ``*_deg`` keys
are converted on load.

Shapes used across the core (N = number of SPs):

- ``Transform``: (4, 4) homogeneous transform ``T_a_b`` (pose of frame b in a).
- ``Plates``: (N + 1, 4, 4) plate poses ``T_base_plate[i]``, base first.
- ``LegArray``: (N, 6) one number per leg (m or N), SP 0 first.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np
import yaml

from assembler_ros.core.chain import compose
from assembler_ros.core.checks import finite_array, is_finite_number, is_integer
from assembler_ros.core.transforms import rot_z, taa_to_transform


class ConfigError(ValueError):
    """A configuration value is missing, malformed or physically impossible."""


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)  # eq=False: hash by identity (arrays are unhashable)
class SPGeometry:
    """One Stewart platform: joint tables and kinematic limits.

    Attributes:
        joints_bottom: (6, 3) m, leg bottom joints in the bottom-plate frame.
        joints_top: (6, 3) m, leg top joints in the top-plate frame.
        T_bottom_top_rest: (4, 4) rest pose of the top plate in the bottom frame.
        length_min, length_max: m, leg length bounds.
        angle_max: rad, leg deviation from its rest direction at either end.
        rotation_max: rad, bound on the angle between R e_k and e_k.
    """

    joints_bottom: np.ndarray
    joints_top: np.ndarray
    T_bottom_top_rest: np.ndarray
    length_min: float
    length_max: float
    angle_max: float
    rotation_max: float

    @property
    def rest_legs(self) -> np.ndarray:
        """(6, 3) m, rest leg vectors (top joint minus bottom joint), bottom frame."""
        R, p = self.T_bottom_top_rest[:3, :3], self.T_bottom_top_rest[:3, 3]
        return self.joints_top @ R.T + p - self.joints_bottom


_ARRAY_FIELDS = (
    "joints_bottom",
    "joints_top",
    "rest_pose",
    "plate_masses",
    "payload_point",
    "gravity",
)


@dataclasses.dataclass(frozen=True, eq=False)  # eq=False: arrays have no truth value
class AssemblerConfig:
    """A whole chain. Arrays are read-only; use :meth:`replace` to change values."""

    num_sps: int
    joints_bottom: np.ndarray  # (6, 3) m, SP 0
    joints_top: np.ndarray  # (6, 3) m, SP 0
    odd_sp_rotation: float  # rad about z
    rest_pose: np.ndarray  # (6,) TAA of an SP's top plate at rest
    length_min: float
    length_max: float
    angle_max: float
    rotation_max: float
    motor_mass: float
    motor_cog: float
    shaft_mass: float
    shaft_cog: float
    force_max: float
    velocity_max: float  # m/s, any leg
    acceleration_max: float  # m/s^2, any leg
    plate_masses: np.ndarray  # (N + 1,) kg
    payload_mass: float
    payload_point: np.ndarray  # (3,) m, end-effector frame
    gravity: np.ndarray  # (3,) m/s^2, base frame
    # Collision geometry (core/collision.py); optional in the file, defaults below.
    leg_radius: float = 0.02  # m, radius of a leg's capsule
    plate_radius: float = 0.19  # m, radius of a plate's disc
    plate_thickness: float = 0.02  # m, one plate's thickness (an interior plate is two)

    def __post_init__(self) -> None:
        for name in _ARRAY_FIELDS:
            try:
                object.__setattr__(self, name, _frozen(getattr(self, name)))
            except (TypeError, ValueError):
                raise ConfigError(
                    f"{_key(name)}: expected numbers, got {getattr(self, name)!r}"
                ) from None
        _validate(self)

    def replace(self, **changes: Any) -> "AssemblerConfig":
        """A copy with the given fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def sp(self, i: int) -> SPGeometry:
        """Geometry of SP ``i`` (odd SPs carry the rotated joint tables)."""
        if not 0 <= i < self.num_sps:
            raise IndexError(f"SP index {i} outside 0..{self.num_sps - 1}")
        return self.sps[i]

    @functools.cached_property  # built once: the kinematics asks for it on every call
    def sps(self) -> tuple[SPGeometry, ...]:
        rest = _frozen(taa_to_transform(self.rest_pose))
        out = []
        for i in range(self.num_sps):
            Rz = rot_z(self.odd_sp_rotation) if i % 2 else np.eye(3)
            out.append(
                SPGeometry(
                    joints_bottom=_frozen(self.joints_bottom @ Rz.T),
                    joints_top=_frozen(self.joints_top @ Rz.T),
                    T_bottom_top_rest=rest,
                    length_min=self.length_min,
                    length_max=self.length_max,
                    angle_max=self.angle_max,
                    rotation_max=self.rotation_max,
                )
            )
        return tuple(out)

    def rest_plates(self) -> np.ndarray:
        """(N + 1, 4, 4) the rest stack: every SP at its rest pose."""
        rest = taa_to_transform(self.rest_pose)
        return compose(np.repeat(rest[None], self.num_sps, axis=0))


# --- loading ---------------------------------------------------------------


class _Key(NamedTuple):
    """What a parameter-file key fills: an AssemblerConfig field, from a scalar (``length``
    None) or a list of ``length`` numbers (-1: checked against num_sps), each made SI by
    ``convert``. ``optional`` keys may be left out (the field's default applies)."""

    field: str
    length: int | None = None
    convert: Callable[[Any], Any] = float
    optional: bool = False


_DEG = math.radians
#: Every key under ``assembler.`` (all required but the collision geometry).
_KEYS: dict[str, _Key] = {
    "num_sps": _Key("num_sps", convert=int),
    "joints.bottom": _Key("joints_bottom", 18),
    "joints.top": _Key("joints_top", 18),
    "joints.odd_sp_rotation_deg": _Key("odd_sp_rotation", convert=_DEG),
    "rest_pose": _Key("rest_pose", 6),
    "leg.length_min": _Key("length_min"),
    "leg.length_max": _Key("length_max"),
    "leg.angle_max_deg": _Key("angle_max", convert=_DEG),
    "leg.motor_mass": _Key("motor_mass"),
    "leg.motor_cog": _Key("motor_cog"),
    "leg.shaft_mass": _Key("shaft_mass"),
    "leg.shaft_cog": _Key("shaft_cog"),
    "leg.force_max": _Key("force_max"),
    "leg.velocity_max": _Key("velocity_max"),
    "leg.acceleration_max": _Key("acceleration_max"),
    "plate_rotation_max_deg": _Key("rotation_max", convert=_DEG),
    "plate_masses": _Key("plate_masses", -1),
    "payload.mass": _Key("payload_mass"),
    "payload.point": _Key("payload_point", 3),
    "gravity": _Key("gravity", 3),
    "leg.radius": _Key("leg_radius", optional=True),
    "plate.radius": _Key("plate_radius", optional=True),
    "plate.thickness": _Key("plate_thickness", optional=True),
}


def _key(field: str) -> str:
    """The parameter-file key of a dataclass field, for error messages."""
    return "assembler." + next(k for k, e in _KEYS.items() if e.field == field)


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"assembler.{key}: expected a number, got {v!r}")
    if not is_finite_number(v):
        raise ConfigError(f"assembler.{key}: must be finite, got {v!r}")
    return float(v)


def config_from_parameters(params: dict[str, Any]) -> AssemblerConfig:
    """Build a config from the ``assembler`` parameter tree (nested or dotted keys).

    Every key of the schema is required but the optional collision geometry
    (``leg.radius``, ``plate.radius``, ``plate.thickness``: the field defaults); unknown
    keys are errors.
    """
    flat = _flatten(params)
    unknown = sorted(set(flat) - set(_KEYS))
    if unknown:
        raise ConfigError(f"assembler.{unknown[0]}: unknown key")
    missing = [k for k, e in _KEYS.items() if k not in flat and not e.optional]
    if missing:
        raise ConfigError(f"assembler.{missing[0]}: missing")
    values: dict[str, Any] = {}
    for key, (field, length, convert, _) in _KEYS.items():
        if key not in flat:
            continue
        v = flat[key]
        if length is None:
            if convert is int:
                if not is_integer(v):
                    raise ConfigError(f"assembler.{key}: expected an integer, got {v!r}")
                values[field] = v
            else:
                values[field] = convert(_number(key, v))
            continue
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"assembler.{key}: expected a list of numbers, got {v!r}")
        arr = np.array([convert(_number(key, x)) for x in v])
        if length > 0 and arr.size != length:
            raise ConfigError(f"assembler.{key}: expected {length} numbers, got {arr.size}")
        values[field] = arr
    values["joints_bottom"] = values["joints_bottom"].reshape(6, 3)
    values["joints_top"] = values["joints_top"].reshape(6, 3)
    return AssemblerConfig(**values)


def _validate(c: AssemblerConfig) -> None:
    """Physical checks; each error names the file key."""
    if not is_integer(c.num_sps):
        raise ConfigError(f"assembler.num_sps: expected an integer, got {c.num_sps!r}")
    scalars = (
        "odd_sp_rotation",
        "length_min",
        "length_max",
        "angle_max",
        "rotation_max",
        "motor_mass",
        "motor_cog",
        "shaft_mass",
        "shaft_cog",
        "force_max",
        "velocity_max",
        "acceleration_max",
        "payload_mass",
        "leg_radius",
        "plate_radius",
        "plate_thickness",
    )
    for name in scalars:
        v = getattr(c, name)
        if not is_finite_number(v):
            raise ConfigError(f"{_key(name)}: expected a finite number, got {v!r}")
    for name in _ARRAY_FIELDS:
        if finite_array(getattr(c, name)) is None:
            raise ConfigError(
                f"{_key(name)}: NaN or infinite value in {getattr(c, name).tolist()}"
            )
    if c.num_sps < 1:
        raise ConfigError(f"assembler.num_sps: must be at least 1, got {c.num_sps}")
    for name in ("joints_bottom", "joints_top"):
        a = getattr(c, name)
        if finite_array(a, (6, 3)) is None:
            raise ConfigError(f"assembler.joints.{name[7:]}: expected 6 finite x,y,z rows")
    if np.shape(c.plate_masses) != (c.num_sps + 1,):
        raise ConfigError(
            f"assembler.plate_masses: expected {c.num_sps + 1} masses (num_sps + 1), "
            f"got {np.size(c.plate_masses)}"
        )
    if np.shape(c.rest_pose) != (6,):
        raise ConfigError("assembler.rest_pose: expected 6 numbers")
    if not 0 < c.length_min < c.length_max:
        raise ConfigError(
            f"assembler.leg.length_min: need 0 < length_min < length_max, "
            f"got {c.length_min} and {c.length_max}"
        )
    if not 0 < c.angle_max < math.pi / 2:
        raise ConfigError("assembler.leg.angle_max_deg: must lie in (0, 90)")
    if not 0 < c.rotation_max <= math.pi:
        raise ConfigError("assembler.plate_rotation_max_deg: must lie in (0, 180]")
    for key, v in (
        ("leg.motor_mass", c.motor_mass),
        ("leg.shaft_mass", c.shaft_mass),
        ("payload.mass", c.payload_mass),
        ("leg.motor_cog", c.motor_cog),
        ("leg.shaft_cog", c.shaft_cog),
    ):
        if not (is_finite_number(v) and v >= 0):
            raise ConfigError(f"assembler.{key}: must be finite and >= 0, got {v}")
    if c.motor_cog + c.shaft_cog > c.length_max:
        raise ConfigError("assembler.leg.motor_cog: motor_cog + shaft_cog exceeds length_max")
    for key, v in (
        ("leg.force_max", c.force_max),
        ("leg.velocity_max", c.velocity_max),
        ("leg.acceleration_max", c.acceleration_max),
    ):
        if not v > 0:
            raise ConfigError(f"assembler.{key}: must be > 0, got {v}")
    for name in ("leg_radius", "plate_radius", "plate_thickness"):
        if not getattr(c, name) > 0:
            raise ConfigError(f"{_key(name)}: must be > 0, got {getattr(c, name)}")
    if np.any(c.plate_masses < 0):
        raise ConfigError(f"assembler.plate_masses: negative mass in {list(c.plate_masses)}")
    for key, a in (("payload.point", c.payload_point), ("gravity", c.gravity)):
        if finite_array(a, (3,)) is None:
            raise ConfigError(f"assembler.{key}: expected 3 finite numbers")
    # The rest pose must be a valid pose of every SP, or nothing downstream is.
    for i in range(min(c.num_sps, 2)):
        lengths = np.linalg.norm(c.sp(i).rest_legs, axis=1)
        if np.any(lengths < c.length_min) or np.any(lengths > c.length_max):
            raise ConfigError(
                f"assembler.rest_pose: rest leg lengths {np.round(lengths, 6).tolist()} of SP {i} "
                f"fall outside [{c.length_min}, {c.length_max}]"
            )


def read_yaml(path: Path, error: type[ValueError]) -> Any:
    """The YAML document in ``path``; ``error`` naming the file when it cannot be read or
    is not YAML."""
    try:
        text = path.read_text()
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise error(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None


def load_config(path: str | os.PathLike | None = None) -> AssemblerConfig:
    """Load and validate a parameter file; ``None`` means the packaged default."""
    path = Path(path) if path is not None else default_config_path()
    doc = read_yaml(path, ConfigError)
    try:
        params = doc["/**"]["ros__parameters"]
    except (TypeError, KeyError):
        raise ConfigError(
            f"{path}: expected a ROS parameter file with '/**: ros__parameters:'"
        ) from None
    if not isinstance(params, dict) or not isinstance(params.get("assembler"), dict):
        raise ConfigError(f"{path}: missing the 'assembler' parameter tree under ros__parameters")
    try:
        return config_from_parameters(params["assembler"])
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def default_config_path() -> Path:
    """The packaged ``config/assembler.yaml``: source tree first, then installed shares."""
    candidates = [Path(__file__).resolve().parents[2] / "config"]
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]
    candidates += [Path(p) / "share" / "assembler_ros" / "config" for p in prefixes if p]
    for c in candidates:
        if (c / "assembler.yaml").is_file():
            return c / "assembler.yaml"
    raise ConfigError("config/assembler.yaml not found in the source tree or any install prefix")
