"""``flightstack sitl --telemetry-scale``: options, emulator arguments, the link counters read."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.app.cli import build_parser
from flightstack.app.sitl import SitlOptions, _emulator_args, read_emulator_stats
from flightstack.core.errors import ConfigError


@pytest.mark.parametrize("link", ["mavlink", "crazyflie"])
def test_the_scale_reaches_the_emulator(link: str, tmp_path: Path) -> None:
    args, _ = _emulator_args(SitlOptions(link=link, telemetry_scale=10.0), tmp_path / "w", tmp_path)
    assert args[args.index("--telemetry-scale") + 1] == "10.0"
    plain, _ = _emulator_args(SitlOptions(link=link), tmp_path / "w", tmp_path)
    assert "--telemetry-scale" not in plain


@pytest.mark.parametrize("scale", [0.5, 51.0, float("nan")])
def test_a_bad_scale_is_refused(scale: float) -> None:
    with pytest.raises(ConfigError, match="--telemetry-scale"):
        SitlOptions(telemetry_scale=scale)


def test_the_cli_takes_the_scale() -> None:
    args = build_parser().parse_args(["sitl", "--telemetry-scale", "10"])
    assert args.telemetry_scale == 10.0
    assert build_parser().parse_args(["sitl"]).telemetry_scale == 1.0


def test_read_emulator_stats_by_kind(tmp_path: Path) -> None:
    log = tmp_path / "emulator.log"
    log.write_text(
        "serving crtp udp://127.0.0.1:1\nstopped at t=3.00 s\n"
        'stats crtp udp://127.0.0.1:1 {"foreign_sender": 12, "rx_packets": 40}\n'
        'stats mavlink udpout:127.0.0.1:2 {"bad_crc": 3}\nstats broken line\n'
    )
    stats = read_emulator_stats(log)
    assert stats == {"crtp": {"foreign_sender": 12, "rx_packets": 40}, "mavlink": {"bad_crc": 3}}
    assert read_emulator_stats(tmp_path / "absent.log") == {}
