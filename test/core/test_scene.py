"""Obstacle scenes (assembler_ros.core.scene): the YAML format, its round trip, every refusal
with a message naming the file, the obstacle and the problem, and the pure ADD / DELETE /
DELETEALL operations."""

import numpy as np
import pytest
import yaml

from assembler_ros.core.scene import (
    Obstacle,
    Scene,
    SceneError,
    load_scene,
    rpy_to_matrix,
    scene_document,
    scene_from_document,
)
from assembler_ros.core.transforms import rot_z, rotvec_to_matrix

POSE_TOL = 1e-12  # m or unitless: a pose through a document's floats and back

SCENE_YAML = """\
ground: -0.1
obstacles:
  - {name: wall, box: [0.1, 1.0, 1.5], position: [0.6, 0.0, 0.75], rpy: [0, 0, 0.3]}
  - {name: ball, sphere: [0.1], position: [0.3, 0.3, 1.2]}
  - {name: post, cylinder: [1.0, 0.05], position: [-0.5, 0.0, 0.5], rotation: [0.1, 0.2, 0.3]}
"""


def obstacle(name, kind="sphere", dims=(0.1,), position=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, 3] = position
    return Obstacle(name, kind, dims, T)


def write(tmp_path, text):
    path = tmp_path / "scene.yaml"
    path.write_text(text)
    return path


def test_load_scene_reads_every_shape_and_orientation(tmp_path):
    scene = load_scene(write(tmp_path, SCENE_YAML))
    assert scene.ground == -0.1
    assert scene.names == ("wall", "ball", "post")
    wall, ball, post = scene.obstacles
    assert (wall.kind, wall.dimensions) == ("box", (0.1, 1.0, 1.5))
    assert (ball.kind, ball.dimensions) == ("sphere", (0.1,))
    assert (post.kind, post.dimensions) == ("cylinder", (1.0, 0.05))
    np.testing.assert_allclose(wall.T_base_obstacle[:3, 3], [0.6, 0.0, 0.75])
    np.testing.assert_allclose(wall.T_base_obstacle[:3, :3], rot_z(0.3), atol=POSE_TOL)
    np.testing.assert_array_equal(ball.T_base_obstacle[:3, :3], np.eye(3))
    np.testing.assert_allclose(
        post.T_base_obstacle[:3, :3], rotvec_to_matrix([0.1, 0.2, 0.3]), atol=POSE_TOL
    )


def test_rpy_is_fixed_axis_roll_pitch_yaw():
    # R = Rz(y) Ry(p) Rx(r): the image of e_x depends on pitch and yaw only
    R = rpy_to_matrix([0.4, np.pi / 2, 0.0])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, -1], atol=POSE_TOL)
    np.testing.assert_allclose(rpy_to_matrix([0, 0, 0.7]), rot_z(0.7), atol=POSE_TOL)


def test_document_round_trip(tmp_path):
    scene = load_scene(write(tmp_path, SCENE_YAML))
    again = scene_from_document(yaml.safe_load(yaml.safe_dump(scene_document(scene))))
    assert again.ground == scene.ground and again.names == scene.names
    for a, b in zip(scene.obstacles, again.obstacles):
        assert (a.kind, a.dimensions) == (b.kind, b.dimensions)
        np.testing.assert_allclose(a.T_base_obstacle, b.T_base_obstacle, atol=POSE_TOL)


def test_empty_documents():
    assert scene_from_document(None).obstacles == ()
    assert scene_from_document({"ground": 0.0}).ground == 0.0
    assert scene_from_document({"obstacles": []}).ground is None
    assert scene_document(Scene()) == {"obstacles": []}


@pytest.mark.parametrize(
    "entry, words",
    [
        ({"name": "w", "box": [1, 1, 1], "colour": "red"}, "obstacle 'w': unknown key 'colour'"),
        ({"name": "w", "box": [1, 1]}, "obstacle 'w': a box has 3 dimensions, got 2"),
        ({"name": "b", "sphere": [0.1, 0.2]}, "obstacle 'b': a sphere has 1 dimensions, got 2"),
        ({"name": "p", "cylinder": [1.0]}, "obstacle 'p': a cylinder has 2 dimensions, got 1"),
        ({"name": "w", "box": [1, 0, 1]}, "obstacle 'w': box dimensions must be finite and > 0"),
        ({"name": "b", "sphere": [-0.1]}, "obstacle 'b': sphere dimensions must be finite"),
        ({"name": "b", "sphere": [float("nan")]}, "obstacle 'b': sphere dimensions must be"),
        ({"name": "b", "sphere": [float("inf")]}, "obstacle 'b': sphere dimensions must be"),
        ({"name": "b", "sphere": ["big"]}, "obstacle 'b': sphere dimensions must be"),
        ({"name": "b", "sphere": 0.1}, "obstacle 'b': sphere dimensions must be a list"),
        ({"name": "x"}, "obstacle 'x': expected exactly one of box, sphere, cylinder"),
        ({"name": "x", "box": [1, 1, 1], "sphere": [1]}, "expected exactly one of"),
        ({"box": [1, 1, 1]}, "obstacle '#0': missing 'name'"),
        ({"name": "w", "box": [1, 1, 1], "position": [0, 0]}, "position must be 3 finite"),
        ({"name": "w", "box": [1, 1, 1], "rpy": [0, "a", 0]}, "obstacle 'w': rpy must be 3"),
        ({"name": "w", "box": [1, 1, 1], "rpy": [0, 0, 0], "rotation": [0, 0, 0]}, "not both"),
        ({"name": "", "box": [1, 1, 1]}, "the name must be a non-empty string"),
        ("wall", "obstacle #0: expected a mapping"),
    ],
)
def test_bad_obstacle_is_refused_naming_file_and_obstacle(tmp_path, entry, words):
    path = write(tmp_path, yaml.safe_dump({"obstacles": [entry]}))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and words in message
    assert "\n" not in message


@pytest.mark.parametrize(
    "text, words",
    [
        ("obstacles: [\n", "not valid YAML"),
        ("- a\n- b\n", "expected a mapping with keys"),
        ("obstacles: {name: w}\n", "obstacles: expected a list"),
        ("walls: []\n", "unknown key 'walls'"),
        ("ground: high\n", "ground: expected a finite number"),
        ("ground: .nan\n", "ground: expected a finite number"),
        ("ground: 0.1\n", "ground: 0.1 m lies above the base plate's underside"),
        (
            "obstacles:\n  - {name: w, sphere: [0.1]}\n  - {name: w, box: [1, 1, 1]}\n",
            "obstacle 'w': duplicate name",
        ),
    ],
)
def test_bad_scene_file_is_refused(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(SceneError, match="^" + str(path).replace(".", r"\.")) as info:
        load_scene(path)
    assert words in str(info.value)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "nope.yaml")


def test_obstacle_refuses_a_bad_transform():
    with pytest.raises(SceneError, match="finite"):
        Obstacle("b", "sphere", (0.1,), np.full((4, 4), np.nan))
    T = np.eye(4)
    T[:3, :3] *= 2.0
    with pytest.raises(SceneError, match="not a rotation matrix"):
        Obstacle("b", "sphere", (0.1,), T)
    with pytest.raises(SceneError, match="unknown shape 'cone'"):
        Obstacle("c", "cone", (0.1,), np.eye(4))


def test_scene_and_obstacle_are_frozen():
    o = obstacle("b")
    scene = Scene((o,))
    with pytest.raises(AttributeError):
        scene.ground = 0.0
    with pytest.raises(ValueError):
        o.T_base_obstacle[0, 3] = 1.0


def test_add_replaces_by_name_in_place_delete_and_delete_all():
    a, b = obstacle("a"), obstacle("b")
    scene = Scene((a,), ground=0.0)
    two = scene.with_obstacle(b)
    assert two.names == ("a", "b") and scene.names == ("a",)  # pure: the original stays
    moved = obstacle("a", "box", (1.0, 1.0, 1.0), (0.5, 0.0, 0.0))
    replaced = two.with_obstacle(moved)
    assert replaced.names == ("a", "b") and replaced.obstacles[0] is moved
    assert replaced.without("a").names == ("b",)
    with pytest.raises(KeyError, match="no obstacle 'c'"):
        replaced.without("c")
    cleared = replaced.empty()
    assert cleared.obstacles == () and cleared.ground == 0.0
