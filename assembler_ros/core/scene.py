"""Obstacle scenes: named solid primitives and an optional ground plane (msg_docs/scene.md).

Shapes follow shape_msgs/SolidPrimitive, each in its own frame ``T_base_obstacle``
(pose in ``base_link``, m):

- ``box``: dimensions (x, y, z), full side lengths, centred at the origin;
- ``sphere``: (radius,), centred at the origin;
- ``cylinder``: (height, radius), axis along the obstacle's z, centred at the origin.

A scene is immutable; :meth:`Scene.with_obstacle`, :meth:`Scene.without` and
:meth:`Scene.empty` are the pure counterparts of a visualization_msgs/Marker's ADD,
DELETE and DELETEALL. Pure numpy: the collision model (core/collision.py) turns a scene
into geometry.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from assembler_ros.core.checks import finite_array, is_finite_number
from assembler_ros.core.config import read_yaml
from assembler_ros.core.transforms import rotvec_to_matrix, transform_to_taa

#: Number of dimensions of each shape (shape_msgs/SolidPrimitive).
DIMENSIONS = {"box": 3, "sphere": 1, "cylinder": 2}
#: Keys of an obstacle entry besides its shape key.
_OBSTACLE_KEYS = {"name", "position", "rpy", "rotation"}
_SCENE_KEYS = {"ground", "obstacles"}


class SceneError(ValueError):
    """A scene file or document is malformed (the message names the file and obstacle)."""


@dataclasses.dataclass(frozen=True, eq=False)  # eq=False: arrays have no truth value
class Obstacle:
    """One solid primitive.

    Attributes:
        name: unique within a scene; the collision model calls it ``obstacle <name>``.
        kind: ``box``, ``sphere`` or ``cylinder``.
        dimensions: m, see the module docstring.
        T_base_obstacle: (4, 4) pose of the shape's frame in base_link (read-only).
    """

    name: str
    kind: str
    dimensions: tuple[float, ...]
    T_base_obstacle: np.ndarray

    def __post_init__(self) -> None:
        problem = _obstacle_problem(self)
        if problem:
            raise SceneError(f"obstacle {self.name!r}: {problem}")
        T = np.array(self.T_base_obstacle, dtype=float)
        T.setflags(write=False)
        object.__setattr__(self, "T_base_obstacle", T)
        object.__setattr__(self, "dimensions", tuple(float(d) for d in self.dimensions))


def _obstacle_problem(o: Obstacle) -> str | None:
    """What is wrong with an obstacle's fields, or None."""
    if not isinstance(o.name, str) or not o.name:
        return "the name must be a non-empty string"
    if o.kind not in DIMENSIONS:
        return f"unknown shape {o.kind!r} (expected one of {', '.join(DIMENSIONS)})"
    dims = tuple(o.dimensions)
    if len(dims) != DIMENSIONS[o.kind]:
        return f"a {o.kind} has {DIMENSIONS[o.kind]} dimensions, got {len(dims)}"
    for d in dims:
        if not is_finite_number(d) or not d > 0:
            return f"{o.kind} dimensions must be finite and > 0, got {list(dims)}"
    T = finite_array(o.T_base_obstacle, (4, 4))
    if T is None:
        return "T_base_obstacle must be a finite (4, 4) transform"
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=_ORTHONORMAL_TOL) or np.linalg.det(R) < 0:
        return "T_base_obstacle's rotation is not a rotation matrix"
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        return "T_base_obstacle's last row must be [0, 0, 0, 1]"
    return None


#: Tolerance on R^T R = I for an obstacle's rotation (rotations from files carry rounding).
_ORTHONORMAL_TOL = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """Obstacles and an optional ground plane.

    Attributes:
        obstacles: names unique.
        ground: m, z of a horizontal ground plane in base_link (everything below it is
            solid), or None for none. The base plate stands on z = 0, so the ground must
            not lie above it (ground <= 0).
    """

    obstacles: tuple[Obstacle, ...] = ()
    ground: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        names = [o.name for o in self.obstacles]
        for o in self.obstacles:
            if not isinstance(o, Obstacle):
                raise SceneError(f"expected Obstacle entries, got {type(o).__name__}")
            if names.count(o.name) > 1:
                raise SceneError(f"obstacle {o.name!r}: duplicate name")
        if self.ground is not None:
            if not is_finite_number(self.ground):
                raise SceneError(f"ground: expected a finite number, got {self.ground!r}")
            if self.ground > 0:
                raise SceneError(
                    f"ground: {self.ground} m lies above the base plate's underside (z = 0)"
                )
            object.__setattr__(self, "ground", float(self.ground))

    @property
    def names(self) -> tuple[str, ...]:
        """Obstacle names, in scene order."""
        return tuple(o.name for o in self.obstacles)

    def with_obstacle(self, obstacle: Obstacle) -> "Scene":
        """ADD: a scene with ``obstacle`` added, or replacing the one of the same name (in
        its place)."""
        if obstacle.name in self.names:
            kept = tuple(obstacle if o.name == obstacle.name else o for o in self.obstacles)
        else:
            kept = self.obstacles + (obstacle,)
        return dataclasses.replace(self, obstacles=kept)

    def without(self, name: str) -> "Scene":
        """DELETE: the scene without obstacle ``name``; KeyError naming it when absent."""
        if name not in self.names:
            raise KeyError(f"no obstacle {name!r} in the scene (have: {list(self.names)})")
        return dataclasses.replace(
            self, obstacles=tuple(o for o in self.obstacles if o.name != name)
        )

    def empty(self) -> "Scene":
        """DELETEALL: no obstacles; the ground is kept (it is not a marker)."""
        return dataclasses.replace(self, obstacles=())


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """(3, 3) R = Rz(yaw) Ry(pitch) Rx(roll) from (3,) [roll, pitch, yaw] rad (fixed axes x,
    y, z, the URDF / tf convention)."""
    roll, pitch, yaw = np.diag(np.asarray(rpy, dtype=float))  # one axis-angle per row
    return rotvec_to_matrix(yaw) @ rotvec_to_matrix(pitch) @ rotvec_to_matrix(roll)


def _obstacle_from_entry(entry: Any, index: int) -> Obstacle:
    """One obstacle from its document entry; SceneError naming the obstacle."""
    if not isinstance(entry, dict):
        raise SceneError(f"obstacle #{index}: expected a mapping, got {entry!r}")
    label = f"obstacle {entry.get('name', f'#{index}')!r}"
    shapes = [k for k in entry if k in DIMENSIONS]
    unknown = sorted(str(k) for k in entry if k not in DIMENSIONS and k not in _OBSTACLE_KEYS)
    if unknown:
        raise SceneError(f"{label}: unknown key {unknown[0]!r}")
    if "name" not in entry:
        raise SceneError(f"{label}: missing 'name'")
    if len(shapes) != 1:
        raise SceneError(f"{label}: expected exactly one of {', '.join(DIMENSIONS)}")
    if "rpy" in entry and "rotation" in entry:
        raise SceneError(f"{label}: give 'rpy' or 'rotation', not both")
    kind = shapes[0]
    dims = entry[kind]
    if not isinstance(dims, (list, tuple)):
        raise SceneError(f"{label}: {kind} dimensions must be a list, got {dims!r}")
    vectors = {}
    for key in ("position", "rpy", "rotation"):
        v = entry.get(key, [0.0, 0.0, 0.0])
        if not isinstance(v, (list, tuple)) or not all(is_finite_number(x) for x in v):
            raise SceneError(f"{label}: {key} must be 3 finite numbers, got {v!r}")
        if len(v) != 3:
            raise SceneError(f"{label}: {key} must be 3 finite numbers, got {len(v)}")
        vectors[key] = np.array(v, dtype=float)
    T = np.eye(4)
    T[:3, 3] = vectors["position"]
    if "rpy" in entry:
        T[:3, :3] = rpy_to_matrix(vectors["rpy"])
    else:
        T[:3, :3] = rotvec_to_matrix(vectors["rotation"])
    return Obstacle(str(entry["name"]), kind, tuple(dims), T)


def scene_from_document(doc: Any) -> Scene:
    """A scene from its document (the YAML file's content, msg_docs/scene.md).

    SceneError naming the obstacle and the problem for an unknown key, a wrong number of
    dimensions, a non-positive or non-finite dimension or a duplicate name.
    """
    if doc is None:
        return Scene()
    if not isinstance(doc, dict):
        raise SceneError(f"expected a mapping with keys {sorted(_SCENE_KEYS)}, got {doc!r}")
    unknown = sorted(str(k) for k in doc if k not in _SCENE_KEYS)
    if unknown:
        raise SceneError(f"unknown key {unknown[0]!r} (expected {sorted(_SCENE_KEYS)})")
    entries = doc.get("obstacles") or []
    if not isinstance(entries, list):
        raise SceneError(f"obstacles: expected a list, got {entries!r}")
    ground = doc.get("ground")
    if ground is not None and not is_finite_number(ground):
        raise SceneError(f"ground: expected a finite number, got {ground!r}")
    return Scene(tuple(_obstacle_from_entry(e, i) for i, e in enumerate(entries)), ground)


def scene_document(scene: Scene) -> dict[str, Any]:
    """The document of a scene (round trip of :func:`scene_from_document`); rotations are
    written as rotation vectors (``rotation``, rad, angle in [0, pi])."""
    doc: dict[str, Any] = {}
    if scene.ground is not None:
        doc["ground"] = scene.ground
    doc["obstacles"] = [
        {
            "name": o.name,
            o.kind: list(o.dimensions),
            "position": [float(x) for x in o.T_base_obstacle[:3, 3]],
            "rotation": [float(x) for x in transform_to_taa(o.T_base_obstacle)[3:]],
        }
        for o in scene.obstacles
    ]
    return doc


def load_scene(path: str | os.PathLike) -> Scene:
    """Load a scene file (YAML, msg_docs/scene.md); SceneError naming the file."""
    path = Path(path)
    doc = read_yaml(path, SceneError)
    try:
        return scene_from_document(doc)
    except SceneError as e:
        raise SceneError(f"{path}: {e}") from None
