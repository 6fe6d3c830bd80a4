"""URI -> bridge wiring: schemes, lazy imports, typed errors for bad input."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from flightstack.app import wiring
from flightstack.transport import DependencyMissing, UnsupportedLink, Vehicle


@pytest.mark.parametrize(
    ("uri", "match"),
    [
        ("bogus:x", "unknown link scheme 'bogus'"),
        ("no-scheme", "has no scheme"),
        ("radio://0/80/2M", "did you mean crazyflie:"),
        ("udpin:0.0.0.0:14550", "did you mean mavlink:"),
        (":x", "has no scheme"),
    ],
)
def test_bad_link_uris_are_rejected_with_a_clear_message(uri: str, match: str) -> None:
    with pytest.raises(UnsupportedLink, match=match):
        wiring.make_vehicle(uri)


@pytest.mark.parametrize(
    "uri",
    ["mavlink:udpin:0.0.0.0", "mavlink:tcp:host", "mavlink:ftp:x:1", "mavlink:udpout:h:99999"],
)
def test_malformed_mavlink_targets(uri: str) -> None:
    with pytest.raises(UnsupportedLink, match="expected"):
        wiring.make_vehicle(uri)


def test_malformed_crazyflie_target() -> None:
    with pytest.raises(UnsupportedLink, match="radio://0/80/2M"):
        wiring.make_vehicle("crazyflie:bluetooth:cf")


def test_bridges_are_loaded_lazily_by_string() -> None:
    for spec in wiring.VEHICLE_BRIDGES.values():
        assert ":" in spec
    vehicle = wiring.open_vehicle("fake:room", timeout_s=1.0)
    assert isinstance(vehicle, Vehicle)
    assert vehicle.info.protocol == "fake"
    vehicle.close()


def test_flightstack_does_not_import_the_bridges_statically() -> None:
    source = Path(wiring.__file__).read_text(encoding="utf-8")
    assert "import firmware_bridge" not in source
    assert "from firmware_bridge" not in source


def test_unknown_bridge_option_is_a_config_error() -> None:
    with pytest.raises(UnsupportedLink, match="unknown option"):
        wiring.make_vehicle("mavlink:udpin:127.0.0.1:14550", colour="red")


def test_entry_point_errors() -> None:
    with pytest.raises(DependencyMissing, match="cannot import"):
        wiring.load_entry_point("no_such_module_here:X")
    with pytest.raises(UnsupportedLink, match="no attribute"):
        wiring.load_entry_point("flightstack.transport.fake:Nope")


def test_missing_motioncapture_names_the_pip_package(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "motioncapture", None)  # makes the import fail
    with pytest.raises(DependencyMissing, match="pip install motioncapture"):
        wiring.open_mocap("motioncapture:optitrack:127.0.0.1/cf1")


def test_unknown_mocap_and_range_schemes() -> None:
    with pytest.raises(UnsupportedLink, match="known: motioncapture:, simmocap:"):
        wiring.open_mocap("vicon:1.2.3.4")
    with pytest.raises(UnsupportedLink, match="expected one of"):
        wiring.open_range_source("can:pcan:0")


def test_the_store_queues_every_scan_for_a_reader_that_fell_behind() -> None:
    from flightstack.core.types import RangeScan
    from flightstack.transport.store import TelemetryStore

    store = TelemetryStore(ranges_queue_len=3)
    scans = [RangeScan.from_readings([0.0], [1.0], 4.0, timestamp_s=float(t)) for t in range(5)]
    for scan in scans[:2]:
        store.set_ranges(scan)
    assert [s.timestamp_s for s in store.new_ranges()] == [0.0, 1.0]
    assert store.new_ranges() == []  # taken once
    for scan in scans:
        store.set_ranges(scan)
    # bounded: the oldest beyond the queue's length are dropped; the latest is still there
    assert [s.timestamp_s for s in store.new_ranges()] == [2.0, 3.0, 4.0]
    assert store.ranges() is scans[-1]
