"""TOML flight files -> frozen configs; unknown keys and bad values are refused."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flightstack.app.config import flight_from_dict, load_flight_config, mission_from_table
from flightstack.core.errors import ConfigError

FLIGHT = """
[link]
uri = "crazyflie:radio://0/80/2M/E7E7E7E7E7"

[mocap]
uri = "motioncapture:optitrack:192.168.0.135:cf1"
rate_hz = 120

[mission]
profile = "arena"
cruise_height_m = 0.8

[mission.selection]
selector = "nearest_path"

[mission.spin]
yaw_rate_rad_s = 0.4

[mission.controller.xy]
kp = 1.2
"""


def test_flight_file_is_read_onto_the_profile_defaults(tmp_path: Path) -> None:
    path = tmp_path / "flight.toml"
    path.write_text(FLIGHT)
    cfg = load_flight_config(path)
    assert cfg.link_uri.startswith("crazyflie:radio://")
    assert cfg.mocap_rate_hz == 120.0
    m = cfg.mission
    assert m.profile == "arena"
    assert m.map.side_m == 5.0  # from the arena profile
    assert m.cruise_height_m == 0.8
    assert m.selection.selector == "nearest_path"
    assert m.spin.yaw_rate_rad_s == 0.4
    assert m.spin.stop_threshold_rad == pytest.approx(0.15)  # untouched default
    assert m.controller.xy.kp == 1.2
    assert m.controller.xy.ki == pytest.approx(0.01)
    assert m.mapper.max_range_m == 1.07  # the arena's range (cells freed by their centre)
    assert m.mapper.free_within_range


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"nonsense": 1}, "unknown"),
        ({"spin": {"yaw_rate": 1.0}}, "unknown key"),
        ({"spin": {"yaw_rate_rad_s": "fast"}}, "number"),
        ({"spin": {"yaw_rate_rad_s": -1.0}}, "> 0"),
        ({"failsafe": {"brake_decel_m_s2": 0.0}}, "brake_decel_m_s2"),
        ({"settle_radius_m": -0.1}, "settle_radius_m"),
        ({"selection": {"selector": "magic"}}, "selector"),
        ({"profile": "moon"}, "profile"),
    ],
)
def test_bad_mission_tables_are_refused(table: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        mission_from_table(table)


def test_bad_files_and_tables(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_flight_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[link\nuri=")
    with pytest.raises(ConfigError, match="TOML"):
        load_flight_config(bad)
    with pytest.raises(ConfigError, match="unknown table"):
        flight_from_dict({"vehicle": {}})
    with pytest.raises(ConfigError):
        flight_from_dict({"mocap": {"rate_hz": math.inf}})


def test_the_sweep_fill_is_set_from_toml_and_checked() -> None:
    on = mission_from_table({"profile": "arena", "sweep_fill": {"max_gap_m": 0.2}})
    assert on.sweep_fill.enabled
    assert on.sweep_fill.margin_m == pytest.approx(0.15)  # untouched keys keep their defaults
    assert not mission_from_table({"profile": "arena"}).sweep_fill.enabled
    assert mission_from_table({"profile": "default"}).sweep_fill.max_gap_m == pytest.approx(0.2)
    with pytest.raises(ConfigError, match="max_gapm"):
        mission_from_table({"sweep_fill": {"max_gapm": 0.2}})
    with pytest.raises(ConfigError, match="SweepFillConfig"):
        mission_from_table({"sweep_fill": {"max_gap_m": -0.2}})


def test_the_example_flight_file_loads_with_its_stopping_model() -> None:
    example = Path(__file__).resolve().parents[3] / "docs" / "examples" / "flight_arena_sitl.toml"
    cfg = load_flight_config(example)
    fs = cfg.mission.failsafe
    assert (fs.stop_reaction_s, fs.brake_decel_m_s2) == (0.4, 1.6)
    assert fs.safety_distance_m == pytest.approx(0.17)


def test_the_example_flight_file_flies_the_values_sitl_gives_the_crazyflie() -> None:
    # The file says its mission values are `flightstack sitl`'s for this airframe; a value
    # changed in one place only would make `flightstack fly` and the SITL tables disagree.
    from flightstack.app.sitl import (
        AIRFRAME_RADIUS_M,
        CRAWL_MARGIN_M,
        SAFETY_MARGIN_M,
        UNKNOWN_MARGIN_M,
        planner_radius_m,
    )

    example = Path(__file__).resolve().parents[3] / "docs" / "examples" / "flight_arena_sitl.toml"
    m = load_flight_config(example).mission
    body = AIRFRAME_RADIUS_M["crazyflie"]
    assert m.planner.robot_radius_m == pytest.approx(planner_radius_m("arena", "crazyflie"))
    assert m.path_clearance_m == pytest.approx(body + UNKNOWN_MARGIN_M)
    assert m.failsafe.safety_distance_m == pytest.approx(body + SAFETY_MARGIN_M)
    assert m.failsafe.crawl_floor_m == pytest.approx(body + CRAWL_MARGIN_M)
    assert m.standoff_max_m == 1.5
