"""``flightstack sitl --signing-key``: options, emulator arguments and the summary's counters."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flightstack.app.sitl import SitlOptions, _emulator_args, signing_summary
from flightstack.core.errors import ConfigError


def test_a_key_signs_the_emulator_and_restricts_it_to_the_bridge(tmp_path: Path) -> None:
    key = tmp_path / "k.hex"
    key.write_text("00" * 32)
    args, uri = _emulator_args(SitlOptions(signing_key=key), tmp_path / "w.json", tmp_path)
    assert args[args.index("--signing-key") + 1] == str(key)  # the path, never the key
    assert args[args.index("--accept-from") + 1] == "255:191"
    assert uri.startswith("mavlink:udpin:127.0.0.1:")
    plain, _ = _emulator_args(SitlOptions(), tmp_path / "w.json", tmp_path)
    assert "--signing-key" not in plain
    assert "--accept-from" not in plain


def test_a_key_needs_the_mavlink_link_and_an_existing_file(tmp_path: Path) -> None:
    key = tmp_path / "k.hex"
    key.write_text("00" * 32)
    with pytest.raises(ConfigError, match="needs --link mavlink"):
        SitlOptions(link="crazyflie", signing_key=key)
    with pytest.raises(ConfigError, match="no key file"):
        SitlOptions(signing_key=tmp_path / "absent")


def test_signing_summary_reads_the_emulator_stats_line(tmp_path: Path) -> None:
    log = tmp_path / "emulator.log"
    stats = {"rx_messages": 40, "unsigned": 3, "replayed": 2, "foreign_sender": 1}
    log.write_text(f"ready\nstats mavlink udpout:127.0.0.1:1 {json.dumps(stats)}\n")
    out = signing_summary({"bad_signature": 5, "not_from_vehicle": 9}, log)
    assert out == {
        "bridge_refused": {"unsigned": 0, "bad_signature": 5, "replayed": 0},
        "emulator_refused": {"unsigned": 3, "bad_signature": 0, "replayed": 2, "foreign_sender": 1},
        "emulator_handled": 40,
    }
    missing = signing_summary({}, tmp_path / "none.log")
    assert missing["emulator_handled"] == 0
