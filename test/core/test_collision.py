"""Collision model (assembler_ros.core.collision): distances against closed forms (a sphere
beside a leg, a wall beside the stack, the ground), penetration, self-collision of valid and
forced stacks, which pairs are checked, and the collision geometry of the description."""

import copy
from pathlib import Path

import coal
import numpy as np
import pytest
import yaml

from assembler_ros.core.collision import Clearance, CollisionModel, obstacle_body, plate_offsets
from assembler_ros.core.config import ConfigError, config_from_parameters
from assembler_ros.core.scene import Obstacle, Scene
from assembler_ros.core.statics import leg_joints

DISTANCE_TOL = 1e-6  # m: coal's GJK/EPA against a closed form (it converges to ~1e-10 m)
RANDOM_STACKS = 50  # random valid stacks checked for self-collision
DEFAULT_FILE = Path(__file__).resolve().parents[2] / "config" / "assembler.yaml"


@pytest.fixture(scope="module")
def model(config):
    return CollisionModel(config)


def at(position, R=None):
    T = np.eye(4)
    T[:3, 3] = position
    if R is not None:
        T[:3, :3] = R
    return T


def segment_point_distance(a, b, p):
    """|p - closest point of segment ab|, m."""
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def vertical_leg_config(config):
    """The description with every leg vertical at rest (top joints over the bottom ones)."""
    top = config.joints_bottom.copy()
    top[:, 2] = -config.joints_bottom[:, 2]
    return config.replace(joints_top=top)


@pytest.mark.parametrize("gap", [0.03, 0.01, -0.005])  # under the legs' 0.04 m self-distance
def test_sphere_beside_a_leg_is_segment_distance_minus_radii(config, gap):
    vertical = vertical_leg_config(config)
    model = CollisionModel(vertical)
    plates = vertical.rest_plates()
    bottom, top = leg_joints(vertical, plates)
    a, b = bottom[1, 2], top[1, 2]  # sp1_leg2
    radius = 0.03
    outward = np.array([a[0], a[1], 0.0]) / np.hypot(a[0], a[1])
    # beside the leg at a third of its height: closest point inside the segment
    centre = a + (b - a) / 3 + outward * (config.leg_radius + radius + gap)
    scene = Scene((Obstacle("ball", "sphere", (radius,), at(centre)),))
    c = model.clearance(plates, scene)
    expected = segment_point_distance(a, b, centre) - config.leg_radius - radius
    assert abs(expected - gap) < DISTANCE_TOL  # the construction itself
    assert abs(c.obstacle_distance - expected) < DISTANCE_TOL
    assert c.pair == ("sp1_leg2", obstacle_body("ball"))
    assert c.distance == min(c.self_distance, c.obstacle_distance)
    assert c.ok(0.0) is (gap > 0) and (c.status == "collision") is (gap <= 0)


@pytest.mark.parametrize("d", [0.22, 0.2, 0.191])  # nearer than the legs' 0.04 m to each other
def test_wall_beside_the_rest_stack_is_its_distance_minus_plate_radius(config, model, d):
    # a wall at x >= d covering the whole stack; the plates' rims stick out furthest
    wall = Obstacle("wall", "box", (0.1, 4.0, 4.0), at([d + 0.05, 0.0, 1.0]))
    c = model.clearance(config.rest_plates(), Scene((wall,)))
    assert abs(c.obstacle_distance - (d - config.plate_radius)) < DISTANCE_TOL
    assert c.pair[0].startswith("plate") and c.pair[1] == obstacle_body("wall")


def test_wall_into_the_stack_is_a_collision(config, model):
    wall = Obstacle("wall", "box", (0.1, 4.0, 4.0), at([0.15 + 0.05, 0.0, 1.0]))
    c = model.clearance(config.rest_plates(), Scene((wall,)))
    assert c.distance <= 0 and c.status == "collision" and not c.ok(0.0)
    assert c.pair[1] == obstacle_body("wall")


def test_ground_below_the_stack(config, model):
    plates = config.rest_plates()
    # plate 1's underside is the lowest body the ground is checked against
    lowest = plates[1, 2, 3] - config.plate_thickness
    for ground in (0.0, -0.3):
        c = model.clearance(plates, Scene(ground=ground))
        assert abs(c.obstacle_distance - (lowest - ground)) < DISTANCE_TOL
    # the base plate stands on z = 0 and SP 0's caps dip below it: neither is checked
    c = model.clearance(plates, Scene(ground=0.0))
    assert c.status == "clear" and c.distance == c.self_distance


def test_ground_hit_by_a_bent_stack(config, model):
    # plate 2 forced 0.1 m under a ground at z = -0.1: penetration, reported <= 0
    plates = config.rest_plates()
    plates[2] = at([0.0, 0.0, -0.2])
    c = model.clearance(plates, Scene(ground=-0.1))
    assert c.obstacle_distance < 0 and not c.ok(0.0)
    assert c.pair[1] == "ground" and c.distance == c.obstacle_distance


def test_rest_and_random_valid_stacks_are_free_of_self_collision(
    config, model, random_valid_stack
):
    rng = np.random.default_rng(4)
    rest = model.clearance(config.rest_plates())
    least = [rest.self_distance]
    for _ in range(RANDOM_STACKS):
        least.append(model.clearance(random_valid_stack(rng)).self_distance)
    print(f"least self-distance: rest {rest.self_distance:.4f} m, random {min(least):.4f} m")
    assert rest.status == "clear" and rest.obstacle_distance == np.inf
    assert min(least) > 0


def test_forced_stack_collides_with_itself(config, model):
    plates = config.rest_plates()
    plates[2] = at([0.0, 0.0, 0.3])  # plate 2 pushed down among SP 0's legs
    c = model.clearance(plates)
    assert c.self_distance < 0 and c.status == "collision"
    assert c.pair in model.self_pairs


def test_plate_into_a_foreign_leg_is_found(config, model):
    plates = config.rest_plates()
    bottom, top = leg_joints(config, plates)
    mid = 0.5 * (bottom[0, 3] + top[0, 3])  # sp0_leg3 halfway up
    plates[4] = at(mid + [0.0, 0.0, config.plate_thickness / 2])  # its disc on that leg
    c = model.clearance(plates)
    assert c.self_distance < -config.leg_radius
    assert "plate4" in c.pair


def test_legs_are_never_checked_against_their_own_plates(config, model):
    names = set(model.self_pairs)
    n = config.num_sps
    for i in range(n):
        for j in range(6):
            leg = f"sp{i}_leg{j}"
            for own in (f"plate{i}", f"plate{i + 1}"):
                assert (own, leg) not in names and (leg, own) not in names
            assert (f"plate{(i + 2) % (n + 1)}", leg) in names or i + 2 > n
    # legs on opposite faces of a shared plate are not paired; two SPs apart they are
    assert ("sp0_leg0", "sp1_leg0") not in names
    assert ("sp0_leg0", "sp2_leg0") in names
    assert ("sp1_leg2", "sp1_leg3") in names
    assert ("plate0", "plate1") in names


def test_own_plates_overlap_the_leg_caps_so_exclusion_matters(config, model):
    # at rest a leg's cap sinks into its plate (joint 16.6 mm above the base frame, a
    # 20 mm capsule): checking that pair would report a collision at every pose
    plates = config.rest_plates()
    bottom, top = leg_joints(config, plates)
    centre, height = plate_offsets(config.num_sps, config.plate_thickness)
    cap = coal.Sphere(config.leg_radius)  # the capsule's bottom cap
    plate = coal.Cylinder(config.plate_radius, height[0])
    tf_cap, tf_plate = coal.Transform3s(), coal.Transform3s()
    tf_cap.setTranslation(bottom[0, 0])
    tf_plate.setTranslation(np.array([0.0, 0.0, centre[0]]))
    d = coal.distance(cap, tf_cap, plate, tf_plate, coal.DistanceRequest(), coal.DistanceResult())
    assert d < 0
    assert model.clearance(plates).status == "clear"


def test_clearances_of_a_path_are_each_stacks(config, model, random_valid_stack):
    rng = np.random.default_rng(2)
    path = np.array([config.rest_plates()] + [random_valid_stack(rng) for _ in range(3)])
    scene = Scene((Obstacle("ball", "sphere", (0.1,), at([0.4, 0.0, 1.0])),), ground=0.0)
    assert model.clearances(path, scene) == [model.clearance(p, scene) for p in path]
    assert model.clearances(path[:0]) == []


def test_scene_change_is_seen_by_the_same_model(config, model):
    plates = config.rest_plates()
    near = Scene((Obstacle("ball", "sphere", (0.1,), at([0.4, 0.0, 1.0])),))
    far = near.without("ball").with_obstacle(Obstacle("ball", "sphere", (0.1,), at([2, 0, 1])))
    assert model.clearance(plates, near).obstacle_distance < (
        model.clearance(plates, far).obstacle_distance
    )
    assert model.clearance(plates, near.empty()).obstacle_distance == np.inf


def test_bad_input_is_refused(config, model):
    with pytest.raises(ValueError, match=r"\(5, 4, 4\)"):
        model.clearance(np.eye(4))
    bad = config.rest_plates()
    bad[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.clearance(bad)
    with pytest.raises(ValueError, match="K, N \\+ 1, 4, 4"):
        model.clearances(config.rest_plates())
    c = Clearance(0.1, ("plate1", "ground"), 0.2, 0.1, "clear")
    assert c.ok(0.05) and not c.ok(0.15)
    for bad_min in (-0.01, float("nan")):
        with pytest.raises(ValueError, match="clearance_min"):
            c.ok(bad_min)


# --- the description's collision geometry (config.py) ------------------------------


@pytest.fixture(scope="module")
def tree():
    return yaml.safe_load(DEFAULT_FILE.read_text())["/**"]["ros__parameters"]["assembler"]


def test_collision_geometry_is_in_the_default_file(config, tree):
    assert tree["leg"]["radius"] == config.leg_radius
    assert tree["plate"] == {"radius": config.plate_radius, "thickness": config.plate_thickness}
    # a description without them gets the documented defaults
    bare = copy.deepcopy(tree)
    del bare["leg"]["radius"], bare["plate"]
    c = config_from_parameters(bare)
    assert (c.leg_radius, c.plate_radius, c.plate_thickness) == (0.02, 0.19, 0.02)


@pytest.mark.parametrize(
    "section, key, value",
    [("leg", "radius", 0.0), ("plate", "radius", -0.1), ("plate", "thickness", float("inf"))],
)
def test_bad_collision_geometry_names_the_key(tree, section, key, value):
    bad = copy.deepcopy(tree)
    bad[section][key] = value
    with pytest.raises(ConfigError, match=f"assembler.{section}.{key}"):
        config_from_parameters(bad)
