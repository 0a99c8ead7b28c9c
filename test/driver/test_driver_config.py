"""Leg-driver settings and their validation (assembler_ros.driver.config)."""

import dataclasses

import pytest
import yaml

from assembler_ros.core.config import ConfigError
from assembler_ros.driver.config import PARAMETERS as TABLE
from assembler_ros.driver.config import ROBOT_FIELDS, DriverConfig, driver_config

PARAMETERS = TABLE.names


def test_defaults_are_valid_and_match_config_leg_driver_yaml(config):
    c = driver_config({}, config)
    assert (c.length_min, c.length_max, c.force_limit) == (
        config.length_min,
        config.length_max,
        config.force_max,
    )
    assert (c.velocity_max, c.acceleration_max) == (config.velocity_max, config.acceleration_max)
    assert c.period == 0.01 and c.bus_load.ok
    from assembler_ros.core.config import default_config_path

    doc = yaml.safe_load((default_config_path().parent / "leg_driver.yaml").read_text())
    params = doc["leg_driver"]["ros__parameters"]
    defaults = DriverConfig()
    assert {n: params[n] for n in PARAMETERS} == {n: getattr(defaults, n) for n in PARAMETERS}


@pytest.mark.parametrize(
    "change, reason",
    [
        (
            {"rate_hz": 250.0},
            r"rate_hz: 250.0 Hz refused: bus load 83.1% .* "
            r"EXCEEDS the 70% limit \(max rate 210 Hz\)",
        ),
        ({"rate_hz": 0.0}, "rate_hz: expected a finite number > 0"),
        ({"rate_hz": float("nan")}, "rate_hz: expected a finite number > 0"),
        ({"rate_hz": 2000.0}, "above 1000 Hz"),
        ({"bitrate": 2_000_000}, "bitrate: expected an integer in"),
        ({"bitrate": 250_000}, "rate_hz: 100.0 Hz refused: bus load 134"),
        ({"max_bus_load": 1.5}, "max_bus_load"),
        ({"start_tolerance": -0.1}, "start_tolerance"),
        ({"goal_tolerance": 0.0}, "goal_tolerance"),
        ({"channel": " "}, "channel: expected a non-empty string"),
        ({"thread_priority": 100}, r"thread_priority: expected an integer in \[0, 99\]"),
        ({"command_timeout": 60.0}, "command_timeout: at most 10 s"),
        ({"path_tolerance": True}, "path_tolerance: expected a finite number"),
    ],
)
def test_bad_values_are_refused_with_the_parameter_and_reason(config, change, reason):
    with pytest.raises(ConfigError, match=reason):
        driver_config(change, config)


def test_robot_limits_are_checked_against_the_wire(config):
    with pytest.raises(ConfigError, match="full scale 1048.575 N"):
        DriverConfig(force_limit=1100.0)
    with pytest.raises(ConfigError, match="exceed what the CAN protocol carries"):
        DriverConfig(length_max=1.2)
    with pytest.raises(ConfigError, match="must be below length_max"):
        DriverConfig(length_min=0.6)
    with pytest.raises(ConfigError, match="velocity_max: expected a finite number > 0"):
        DriverConfig(velocity_max=-1.0)


def test_unknown_parameters_and_other_robots_are_refused(config):
    with pytest.raises(ConfigError, match="rate: unknown leg_driver parameter"):
        driver_config({"rate": 100.0}, config)
    with pytest.raises(ConfigError, match="carries 4 SPs, the config has 3"):
        driver_config({}, config.replace(num_sps=3, plate_masses=[1.0] * 4))
    assert DriverConfig().replace(rate_hz=200.0).bus_load.load == pytest.approx(0.6657)


def test_a_bare_config_has_the_packaged_robots_limits_and_they_are_no_parameters(config):
    bare = DriverConfig()
    assert {f: getattr(bare, f) for f in ROBOT_FIELDS} == {
        f: getattr(config, a) for f, a in ROBOT_FIELDS.items()
    }
    assert ROBOT_FIELDS["force_limit"] == "force_max"
    assert not set(ROBOT_FIELDS) & set(PARAMETERS)
    assert set(PARAMETERS) | set(ROBOT_FIELDS) == {
        f.name for f in dataclasses.fields(DriverConfig)
    }
