"""The flight file's ``[link] signing_key_file`` reaches the MAVLink bridge; it is a path only."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.app.config import load_flight_config
from flightstack.app.wiring import make_vehicle
from flightstack.core.errors import ConfigError

KEY = bytes(range(32))


def _flight(tmp_path: Path, uri: str, key_line: str) -> Path:
    path = tmp_path / "flight.toml"
    path.write_text(f'[link]\nuri = "{uri}"\n{key_line}\n', encoding="utf-8")
    return path


def test_signing_key_file_is_read_and_handed_to_the_bridge(tmp_path: Path) -> None:
    (tmp_path / "k.hex").write_text(KEY.hex())
    cfg = load_flight_config(
        _flight(tmp_path, "mavlink:udpin:127.0.0.1:9", f'signing_key_file = "{tmp_path}/k.hex"')
    )
    assert cfg.bridge_options() == {"signing_key_file": tmp_path / "k.hex"}
    vehicle = make_vehicle(cfg.link_uri, **cfg.bridge_options())
    try:
        assert vehicle.io._key == KEY  # type: ignore[attr-defined]
        assert KEY.hex() not in repr(vehicle.config)  # type: ignore[attr-defined]
    finally:
        vehicle.close()


def test_no_key_no_options(tmp_path: Path) -> None:
    cfg = load_flight_config(_flight(tmp_path, "mavlink:udpin:127.0.0.1:9", ""))
    assert cfg.bridge_options() == {}


def test_a_key_on_a_crazyflie_link_is_refused(tmp_path: Path) -> None:
    path = _flight(tmp_path, "crazyflie:radio://0/80/2M/E7E7E7E7E7", 'signing_key_file = "k"')
    with pytest.raises(ConfigError, match="needs a mavlink: link"):
        load_flight_config(path)


def test_a_missing_key_file_is_a_config_error_naming_it(tmp_path: Path) -> None:
    cfg = load_flight_config(
        _flight(tmp_path, "mavlink:udpin:127.0.0.1:9", 'signing_key_file = "/nonexistent.key"')
    )
    with pytest.raises(ConfigError, match=r"nonexistent\.key"):
        make_vehicle(cfg.link_uri, **cfg.bridge_options())
