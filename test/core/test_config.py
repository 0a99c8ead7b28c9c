"""Configuration loading and validation (assembler_ros.core.config)."""

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from assembler_ros.core.config import (
    ConfigError,
    config_from_parameters,
    default_config_path,
    load_config,
)

EXACT_TOL = 1e-12  # numbers copied from the file: only float conversion error
REST_LENGTH = 0.480437  # m, NOTES.md rest leg length
REST_LENGTH_TOL = 1e-6  # m, NOTES.md gives 6 decimals
JOINT_TOL = 1e-12  # m, rotated joint tables


def rot_z_deg(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def default_doc():
    """The default parameter file as a plain dict (mutate a deep copy)."""
    return yaml.safe_load(default_config_path().read_text())


def test_default_equals_paper_table(config):
    c = config
    assert c.num_sps == 4
    scalars = {
        "length_min": 0.38044,
        "length_max": 0.580434,
        "angle_max": math.radians(55.0),
        "rotation_max": math.radians(60.0),
        "odd_sp_rotation": math.radians(30.0),
        "motor_mass": 0.2,
        "motor_cog": 0.089,
        "shaft_mass": 0.15,
        "shaft_cog": 0.05,
        "force_max": 889.644,
        "payload_mass": 5.0,
    }
    for name, value in scalars.items():
        assert getattr(c, name) == pytest.approx(value, abs=EXACT_TOL), name
    arrays = {
        "plate_masses": [7.235, 14.47, 14.47, 14.47, 7.235],
        "payload_point": [0.0, 0.0, 0.0],
        "gravity": [0.0, 0.0, -9.81],
        "rest_pose": [0.0, 0.0, 0.5069351, 0.0, 0.0, 0.0],
    }
    for name, value in arrays.items():
        np.testing.assert_allclose(getattr(c, name), value, rtol=0, atol=EXACT_TOL, err_msg=name)


def test_joint_tables_are_row_major_xyz(config, default_doc):
    joints = default_doc["/**"]["ros__parameters"]["assembler"]["joints"]
    assert config.joints_bottom.shape == config.joints_top.shape == (6, 3)
    for leg in range(6):
        np.testing.assert_array_equal(
            config.joints_bottom[leg], joints["bottom"][3 * leg : 3 * leg + 3]
        )
        np.testing.assert_array_equal(config.joints_top[leg], joints["top"][3 * leg : 3 * leg + 3])


def test_odd_sp_joint_tables_are_rotated_30_deg(config):
    Rz = rot_z_deg(30.0)
    sp0 = config.sp(0)
    for i in range(config.num_sps):
        sp = config.sp(i)
        R = Rz if i % 2 else np.eye(3)
        for leg in range(6):
            np.testing.assert_allclose(
                sp.joints_bottom[leg], R @ sp0.joints_bottom[leg], rtol=0, atol=JOINT_TOL
            )
            np.testing.assert_allclose(
                sp.joints_top[leg], R @ sp0.joints_top[leg], rtol=0, atol=JOINT_TOL
            )
    with pytest.raises(IndexError):
        config.sp(config.num_sps)


def test_rest_leg_lengths(config):
    for sp in config.sps:
        p = sp.T_bottom_top_rest[:3, 3]
        by_hand = [np.linalg.norm(t + p - b) for b, t in zip(sp.joints_bottom, sp.joints_top)]
        np.testing.assert_allclose(by_hand, REST_LENGTH, rtol=0, atol=REST_LENGTH_TOL)
        np.testing.assert_allclose(
            np.linalg.norm(sp.rest_legs, axis=1), by_hand, rtol=0, atol=JOINT_TOL
        )


def test_config_is_frozen(config):
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.num_sps = 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.sp(0).length_min = 0.1
    arrays = [getattr(config, f.name) for f in dataclasses.fields(config)]
    arrays += [config.sp(1).joints_bottom, config.sp(1).joints_top, config.sp(1).T_bottom_top_rest]
    for a in arrays:
        if isinstance(a, np.ndarray):
            with pytest.raises(ValueError):
                a[...] = 0.0


def test_replace(config):
    masses = np.array([7.235, 14.47, 7.235])
    two = config.replace(num_sps=2, plate_masses=masses)
    assert two.num_sps == 2 and len(two.sps) == 2
    np.testing.assert_array_equal(two.plate_masses, masses)
    assert two.rest_plates().shape == (3, 4, 4)
    assert config.num_sps == 4  # the original is untouched
    masses[0] = 1.0  # the copy does not alias the caller's array
    assert two.plate_masses[0] == 7.235
    with pytest.raises(ConfigError, match="payload.mass"):
        config.replace(payload_mass=-1)
    with pytest.raises(ConfigError, match="plate_masses"):
        config.replace(num_sps=2)  # 5 plate masses for 2 SPs


def test_dotted_parameters_equal_nested(config, default_doc):
    tree = default_doc["/**"]["ros__parameters"]["assembler"]
    dotted = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            dotted.update({f"{k}.{k2}": v2 for k2, v2 in v.items()})
        else:
            dotted[k] = v
    c = config_from_parameters(dotted)
    for f in dataclasses.fields(c):
        np.testing.assert_array_equal(getattr(c, f.name), getattr(config, f.name), err_msg=f.name)


# --- bad parameter files ----------------------------------------------------


def _set(path, value):
    def mutate(a):
        *parents, last = path.split(".")
        for p in parents:
            a = a[p]
        a[last] = value(a[last]) if callable(value) else value

    return mutate


def _delete(path):
    def mutate(a):
        *parents, last = path.split(".")
        for p in parents:
            a = a[p]
        del a[last]

    return mutate


BAD = {
    "unknown_key": (_set("leg.colour", "red"), "leg.colour"),
    "missing_key": (_delete("leg.shaft_cog"), "leg.shaft_cog"),
    "missing_section": (_delete("payload"), "payload."),
    "17_joints": (_set("joints.bottom", lambda v: v[:17]), "joints.bottom"),
    "19_joints": (_set("joints.top", lambda v: v + [0.0]), "joints.top"),
    "4_plate_masses": (_set("plate_masses", lambda v: v[:4]), "plate_masses"),
    "length_min_eq_max": (_set("leg.length_min", 0.580434), "leg.length_min"),
    "length_min_gt_max": (_set("leg.length_min", 0.6), "leg.length_min"),
    "negative_plate_mass": (
        _set("plate_masses", [7.235, 14.47, -1.0, 14.47, 7.235]),
        "plate_masses",
    ),
    "negative_payload_mass": (_set("payload.mass", -5.0), "payload.mass"),
    "nan_scalar": (_set("leg.motor_mass", float("nan")), "leg.motor_mass"),
    "nan_in_list": (_set("gravity", [0.0, float("nan"), -9.81]), "gravity"),
    "string_scalar": (_set("leg.force_max", "lots"), "leg.force_max"),
    "string_in_list": (_set("payload.point", [0.0, "up", 0.0]), "payload.point"),
    "bool_scalar": (_set("leg.shaft_mass", True), "leg.shaft_mass"),
    "float_num_sps": (_set("num_sps", 4.0), "num_sps"),
    "scalar_for_list": (_set("gravity", -9.81), "gravity"),
}


@pytest.mark.parametrize("mutate, key", BAD.values(), ids=BAD.keys())
def test_bad_parameter_file_names_the_key(default_doc, tmp_path, mutate, key):
    doc = copy.deepcopy(default_doc)
    mutate(doc["/**"]["ros__parameters"]["assembler"])
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert f"assembler.{key}" in str(e.value)
    assert str(path) in str(e.value)


def test_mutation_helper_round_trips(default_doc, tmp_path):
    """Control for the test above: the unmodified dump loads."""
    path = tmp_path / "good.yaml"
    path.write_text(yaml.safe_dump(copy.deepcopy(default_doc)))
    c = load_config(path)
    assert c.num_sps == 4


@pytest.mark.parametrize(
    "text, words",
    [
        ("/**:\n  ros__parameters: [unclosed\n", "YAML"),
        ("assembler:\n  num_sps: 4\n", "ros__parameters"),
        ("just a string\n", "ros__parameters"),
        ("/**:\n  ros__parameters:\n    other: 1\n", "assembler"),
    ],
    ids=["not_yaml", "no_ros__parameters", "scalar_document", "no_assembler_tree"],
)
def test_bad_file_structure(tmp_path, text, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(path) in str(e.value) and words in str(e.value)


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(path) in str(e.value)
