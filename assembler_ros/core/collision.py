"""Collision model of the stack: least distances between its bodies and to a scene (coal).

Bodies (msg_docs/scene.md), all in base_link, m:

- ``plate<i>`` (i = 0..N): a cylinder of ``plate_radius`` on its frame's z axis, on the
  inner side of the exterior face the frame's origin marks: the base spans z in
  [0, t] of its frame, the end effector [-t, 0], an interior plate (two plates back to
  back, one frame at the seam) [-t, t], with t = ``plate_thickness``;
- ``sp<i>_leg<j>``: a capsule of ``leg_radius`` from the leg's bottom joint to its top
  joint (its length follows the pose).

Pairs checked among them (self-collision): every pair but a leg with its own two plates
(they share its joints) and a leg of SP i with a leg of SP i + 1 (they stand on opposite
faces of plate i + 1, which lies between them; the angle limit keeps each leg on its own
side, so their capsules can only meet inside the plate). Against a scene: every body with
every obstacle; with the ground, every body but the base plate and SP 0's legs (fixed to
or hinged on the base, their height above a ground at or below z = 0 never changes).

Distances come from coal's narrow phase (GJK/EPA): negative is penetration depth. A pair
is sent to coal only when the bounding spheres of its two bodies could still beat the
least distance found so far, so a call costs a few dozen coal queries.
"""

from __future__ import annotations

import dataclasses
import math

import coal
import numpy as np

from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.joints import joint_names
from assembler_ros.core.scene import Obstacle, Scene
from assembler_ros.core.statics import leg_joints

GROUND = "ground"


@dataclasses.dataclass(frozen=True)
class Clearance:
    """The least distances of one stack.

    Attributes:
        distance: m, least over every checked pair; <= 0 when two bodies touch or
            overlap (then minus the penetration depth).
        pair: the two bodies of ``distance``, e.g. ("sp1_leg3", "obstacle wall"),
            ("plate2", "sp0_leg1"), ("plate4", "ground").
        self_distance: m, least over the robot's own pairs.
        obstacle_distance: m, least over robot-obstacle and robot-ground pairs (inf
            without a scene or with an empty one).
        status: ``clear`` (distance > 0) or ``collision``.
    """

    distance: float
    pair: tuple[str, str]
    self_distance: float
    obstacle_distance: float
    status: str

    def ok(self, clearance_min: float) -> bool:
        """No collision and distance >= clearance_min (m, >= 0)."""
        if not (math.isfinite(clearance_min) and clearance_min >= 0):
            raise ValueError(f"clearance_min must be finite and >= 0 m, got {clearance_min}")
        return self.status == "clear" and self.distance >= clearance_min


def obstacle_body(name: str) -> str:
    """The body name of obstacle ``name`` in a :class:`Clearance` pair."""
    return f"obstacle {name}"


def axis_frames(u: np.ndarray) -> np.ndarray:
    """Rotations R with R e_z = u: columns [x, y, u], x = normalise(a x u) for a the base
    axis (x or y) least aligned with u, y = u x x.

    Args:
        u: (K, 3) unit vectors.
    Returns:
        (K, 3, 3).
    """
    a = np.zeros_like(u)
    a[np.arange(len(u)), np.where(np.abs(u[:, 0]) < 0.9, 0, 1)] = 1.0
    x = np.cross(a, u)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(u, x), u], axis=2)


def plate_offsets(num_sps: int, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre and height of each plate's cylinder along its frame's z:

        base: centre t/2, height t;  end effector: -t/2, t;  interior: 0, 2t.

    Returns:
        ((N + 1,) m, (N + 1,) m).
    """
    centre = np.zeros(num_sps + 1)
    height = np.full(num_sps + 1, 2 * thickness)
    centre[0], centre[-1] = thickness / 2, -thickness / 2
    height[0] = height[-1] = thickness
    return centre, height


def _obstacle_geometry(o: Obstacle) -> tuple[coal.ShapeBase, float]:
    """coal shape of an obstacle and its bounding-sphere radius (m)."""
    d = o.dimensions
    if o.kind == "box":
        return coal.Box(*d), 0.5 * math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if o.kind == "sphere":
        return coal.Sphere(d[0]), d[0]
    return coal.Cylinder(d[1], d[0]), math.hypot(d[1], d[0] / 2)


def _transform(T: np.ndarray) -> coal.Transform3s:
    tf = coal.Transform3s()
    tf.setRotation(np.ascontiguousarray(T[:3, :3]))
    tf.setTranslation(np.ascontiguousarray(T[:3, 3]))
    return tf


@dataclasses.dataclass(frozen=True, eq=False)
class _SceneBodies:
    """A scene's coal objects (built once per Scene object)."""

    scene: Scene
    names: tuple[str, ...]
    shapes: tuple[coal.CollisionGeometry, ...]
    transforms: tuple[coal.Transform3s, ...]
    centres: np.ndarray  # (M, 3) m, bounding-sphere centres (nan for the ground)
    radii: np.ndarray  # (M,) m


class CollisionModel:
    """The stack's coal geometry for one config; :meth:`clearance` poses it and measures.

    Not thread-safe (the geometry is posed in place): one model per thread.
    """

    def __init__(self, config: AssemblerConfig):
        self.config = config
        n = config.num_sps
        self.num_plates = n + 1
        self.names: tuple[str, ...] = tuple(f"plate{i}" for i in range(n + 1)) + tuple(
            joint_names(n)
        )
        self._plate_centre, plate_height = plate_offsets(n, config.plate_thickness)
        self._plates = [coal.Cylinder(config.plate_radius, h) for h in plate_height]
        self._legs = [coal.Capsule(config.leg_radius, 1.0) for _ in range(6 * n)]
        self._shapes: list[coal.CollisionGeometry] = [*self._plates, *self._legs]
        self._tfs = [coal.Transform3s() for _ in self._shapes]
        self._plate_radius = np.hypot(config.plate_radius, plate_height / 2)
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()
        self._self_pairs = self._self_pair_indices()
        # bodies the ground is checked against: not the base plate, not SP 0's legs
        self._ground_bodies = np.array(
            [b for b in range(len(self.names)) if b != 0 and not (n < b < n + 1 + 6)]
        )
        self._scene: _SceneBodies | None = None

    @property
    def self_pairs(self) -> tuple[tuple[str, str], ...]:
        """The body-name pairs checked for self-collision (module docstring)."""
        return tuple((self.names[a], self.names[b]) for a, b in self._self_pairs)

    def _sp_of(self, body: int) -> int | None:
        """SP of a leg body, None for a plate."""
        return None if body < self.num_plates else (body - self.num_plates) // 6

    def _self_pair_indices(self) -> np.ndarray:
        """(P, 2) body indices of the self-collision pairs (module docstring)."""
        pairs = []
        for a in range(len(self.names)):
            for b in range(a + 1, len(self.names)):
                sa, sb = self._sp_of(a), self._sp_of(b)
                if sa is None and sb is not None and a in (sb, sb + 1):
                    continue  # a leg and its own plate
                if sa is not None and sb is not None and abs(sa - sb) == 1:
                    continue  # legs on opposite faces of a shared plate
                pairs.append((a, b))
        return np.array(pairs, dtype=int).reshape(-1, 2)

    def _pose(self, T_base_plate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose every body; returns its bounding spheres ((B, 3) centres, (B,) radii), m."""
        T = np.asarray(T_base_plate, dtype=float)
        if T.shape != (self.num_plates, 4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(
                f"T_base_plate must be a finite ({self.num_plates}, 4, 4) array, got shape "
                f"{T.shape}" + ("" if T.shape != (self.num_plates, 4, 4) else " with NaN/inf")
            )
        bottom, top = (a.reshape(-1, 3) for a in leg_joints(self.config, T))
        axis = top - bottom
        length = np.linalg.norm(axis, axis=1)
        if np.any(length <= 0):
            raise ValueError("a leg has zero length: its bottom and top joints coincide")
        leg_centres = 0.5 * (bottom + top)
        leg_R = axis_frames(axis / length[:, None])
        plate_centres = T[:, :3, 3] + self._plate_centre[:, None] * T[:, :3, 2]
        for i in range(self.num_plates):
            self._tfs[i].setRotation(np.ascontiguousarray(T[i, :3, :3]))
            self._tfs[i].setTranslation(plate_centres[i])
        for k, capsule in enumerate(self._legs):
            capsule.halfLength = 0.5 * length[k]
            tf = self._tfs[self.num_plates + k]
            tf.setRotation(leg_R[k])
            tf.setTranslation(leg_centres[k])
        centres = np.concatenate([plate_centres, leg_centres])
        radii = np.concatenate([self._plate_radius, 0.5 * length + self.config.leg_radius])
        return centres, radii

    def _scene_bodies(self, scene: Scene) -> _SceneBodies:
        """The scene's coal objects, cached for the last scene object seen."""
        if self._scene is not None and self._scene.scene is scene:
            return self._scene
        names, shapes, tfs, centres, radii = [], [], [], [], []
        for o in scene.obstacles:
            shape, radius = _obstacle_geometry(o)
            names.append(obstacle_body(o.name))
            shapes.append(shape)
            tfs.append(_transform(o.T_base_obstacle))
            centres.append(o.T_base_obstacle[:3, 3])
            radii.append(radius)
        if scene.ground is not None:
            names.append(GROUND)
            shapes.append(coal.Halfspace(np.array([0.0, 0.0, 1.0]), scene.ground))
            tfs.append(coal.Transform3s())
            centres.append(np.full(3, np.nan))
            radii.append(0.0)
        self._scene = _SceneBodies(
            scene,
            tuple(names),
            tuple(shapes),
            tuple(tfs),
            np.array(centres, dtype=float).reshape(-1, 3),
            np.array(radii, dtype=float),
        )
        return self._scene

    def _least(
        self,
        lower: np.ndarray,
        pairs: np.ndarray,
        shapes_b: list[coal.CollisionGeometry] | tuple[coal.CollisionGeometry, ...],
        tfs_b: list[coal.Transform3s] | tuple[coal.Transform3s, ...],
    ) -> tuple[float, int]:
        """Least coal distance over ``pairs`` (P, 2) (robot body, index into shapes_b),
        visited by increasing lower bound ``lower`` (P,) m, stopping when the bound cannot
        beat the best. Returns (distance m, row of its pair); (inf, -1) for no pairs."""
        best, best_row = math.inf, -1
        for row in np.argsort(lower, kind="stable"):
            if lower[row] >= best:
                break
            a, b = pairs[row]
            self._result.clear()
            d = coal.distance(
                self._shapes[a], self._tfs[a], shapes_b[b], tfs_b[b], self._request, self._result
            )
            if d < best:
                best, best_row = d, int(row)
        return best, best_row

    def clearance(self, T_base_plate: np.ndarray, scene: Scene | None = None) -> Clearance:
        """Least distances of one stack, to itself and to ``scene``.

        Args:
            T_base_plate: (N + 1, 4, 4) plate poses in base_link.
            scene: obstacles and ground; None for none.
        """
        centres, radii = self._pose(T_base_plate)
        p = self._self_pairs
        lower = np.linalg.norm(centres[p[:, 0]] - centres[p[:, 1]], axis=1)
        lower -= radii[p[:, 0]] + radii[p[:, 1]]
        self_d, row = self._least(lower, p, self._shapes, self._tfs)
        self_pair = (self.names[p[row, 0]], self.names[p[row, 1]])
        obstacle_d, obstacle_pair = math.inf, ("", "")
        if scene is not None and (scene.obstacles or scene.ground is not None):
            bodies = self._scene_bodies(scene)
            pairs, lower = self._scene_pairs(bodies, centres, radii)
            obstacle_d, row = self._least(lower, pairs, bodies.shapes, bodies.transforms)
            if row >= 0:
                obstacle_pair = (self.names[pairs[row, 0]], bodies.names[pairs[row, 1]])
        distance, pair = min((self_d, self_pair), (obstacle_d, obstacle_pair))
        status = "clear" if distance > 0 else "collision"
        return Clearance(float(distance), pair, float(self_d), float(obstacle_d), status)

    def _scene_pairs(
        self, bodies: _SceneBodies, centres: np.ndarray, radii: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(P, 2) pairs (robot body, scene body) and their (P,) distance lower bounds, m:
        bounding spheres apart for obstacles, the sphere's height above the ground."""
        m = len(bodies.names)
        n_obstacles = m - (bodies.scene.ground is not None)
        robot = np.arange(len(self.names))
        pairs = np.stack(np.meshgrid(robot, np.arange(n_obstacles), indexing="ij"), axis=-1)
        pairs = pairs.reshape(-1, 2)
        lower = np.linalg.norm(centres[pairs[:, 0]] - bodies.centres[pairs[:, 1]], axis=1)
        lower -= radii[pairs[:, 0]] + bodies.radii[pairs[:, 1]]
        if bodies.scene.ground is not None:
            g = self._ground_bodies
            ground_pairs = np.stack([g, np.full(len(g), m - 1)], axis=1)
            ground_lower = centres[g, 2] - radii[g] - bodies.scene.ground
            pairs = np.concatenate([pairs, ground_pairs])
            lower = np.concatenate([lower, ground_lower])
        return pairs, lower

    def clearances(self, T_base_plates: np.ndarray, scene: Scene | None = None) -> list[Clearance]:
        """:meth:`clearance` of every stack of a path.

        Args:
            T_base_plates: (K, N + 1, 4, 4) plate poses, base_link (a path's waypoints).
        """
        T = np.asarray(T_base_plates, dtype=float)
        if T.ndim != 4:
            raise ValueError(f"T_base_plates must be (K, N + 1, 4, 4), got shape {T.shape}")
        return [self.clearance(t, scene) for t in T]
