"""The emulator's CRTP endpoint against cflib's unmodified Crazyflie / SyncCrazyflie (udp://).

cflib's UDP driver never retransmits and ``open_link`` waits forever, so every blocking cflib
call here runs through ``within`` (a watchdog thread): a silent emulator fails the test.
"""

from __future__ import annotations

import errno
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from queue import Empty, Queue
from typing import Any, TypeVar

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger
from cflib.crtp.crtpstack import CRTPPacket

from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.sensors import MultiRangerReading
from sim_hil.servers.crtp_server import TAKEOVER_SILENCE_S, CrtpServer

pytestmark = pytest.mark.sil
T = TypeVar("T")
_DRIVERS = threading.Lock()
_initialised: list[bool] = []


def init_cflib() -> None:
    with _DRIVERS:
        if not _initialised:
            cflib.crtp.init_drivers()
            _initialised.append(True)


def within(timeout_s: float, fn: Callable[[], T]) -> T:
    """Run a blocking cflib call with a deadline (cflib itself has none)."""
    box: Queue[tuple[bool, Any]] = Queue()

    def run() -> None:
        try:
            box.put((True, fn()))
        except BaseException as e:  # noqa: BLE001 - handed to the test thread
            box.put((False, e))

    threading.Thread(target=run, daemon=True).start()
    try:
        ok, value = box.get(timeout=timeout_s)
    except Empty:
        raise AssertionError(f"cflib call did not return within {timeout_s} s") from None
    if not ok:
        raise value
    return value  # type: ignore[no-any-return]


class RealTimeLoop:
    """Ticks a bare autopilot (no physics) on the wall clock and polls the server, in a thread."""

    def __init__(self, ap: Autopilot, server: CrtpServer) -> None:
        self.ap, self.server = ap, server
        self._stop = threading.Event()
        self.lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._t0 = time.monotonic()
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self.lock:
                t = time.monotonic() - self._t0
                self.ap.tick(t)
                self.ap.external_pose(0.5, -0.25, 0.0, 0.0)
                self.server.poll(t)
            time.sleep(0.001)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


@pytest.fixture
def bare() -> Iterator[tuple[Autopilot, CrtpServer, RealTimeLoop]]:
    init_cflib()
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    server = CrtpServer(ap, "127.0.0.1", 0, np.random.default_rng(3))
    loop = RealTimeLoop(ap, server)
    yield ap, server, loop
    loop.stop()
    server.close()


def connect(uri: str, cf: Crazyflie, timeout_s: float = 10.0) -> SyncCrazyflie:
    scf = SyncCrazyflie(uri, cf=cf)
    within(timeout_s, scf.open_link)
    within(timeout_s, scf.wait_for_params)
    return scf


def test_connect_reads_params_and_caches_tocs(bare: Any, tmp_path: Path) -> None:
    ap, server, _loop = bare
    scf = connect(server.endpoint, Crazyflie(rw_cache=str(tmp_path)))
    try:
        cf = scf.cf
        assert cf.platform.get_protocol_version() == 12
        assert cf.param.get_value("deck.bcMultiranger") == "1"
        assert cf.param.get_value("deck.bcFlow2") == "1"
        with pytest.raises(AttributeError):
            cf.param.set_value("deck.bcFlow2", 0)
        cf.param.set_value("stabilizer.controller", 2)
        deadline = time.monotonic() + 3.0
        while ap.params.get("stabilizer.controller") != 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ap.params.get("stabilizer.controller") == 2
        assert cf.log.toc.get_element_by_complete_name("range.front").ctype == "uint16_t"
        assert cf.log.toc.get_element_by_complete_name("pm.vbat").ctype == "float"
    finally:
        within(5.0, scf.close_link)
    items_first = server.received["P5C0:2"]
    assert items_first > 20  # the log TOC was downloaded item by item
    assert any(p.name.endswith(".json") for p in tmp_path.iterdir())
    # A new socket takes the link over only once the old client has been silent
    # TAKEOVER_SILENCE_S (a CI run reconnected sooner: cflib's source request went
    # unanswered and cflib, which never resends over UDP, waited forever).
    time.sleep(TAKEOVER_SILENCE_S + 0.2)
    scf = connect(server.endpoint, Crazyflie(rw_cache=str(tmp_path)))
    within(5.0, scf.close_link)
    assert server.received["P5C0:2"] == items_first  # second time from the CRC-keyed cache
    assert server.received["P15C0"] > 0  # link statistics pings, echoed


def test_scan_probe_is_answered(bare: Any) -> None:
    _ap, server, _loop = bare
    host, port = server.endpoint.removeprefix("udp://").split(":")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.settimeout(1.0)  # what cflib's UdpDriver.scan_interface does on 19850-19859
        probe.connect((host, int(port)))
        probe.send(b"\xff")
        assert probe.recv(1024) == b"\xff"


def test_sync_logger_reads_ranges_in_mm(bare: Any) -> None:
    ap, server, loop = bare
    with loop.lock:
        ap.set_ranges(MultiRangerReading(1.234, None, 0.5, 2.0, 0.3), 0.0)
        ap.set_zrange(0.25)
    scf = connect(server.endpoint, Crazyflie())
    try:
        conf = LogConfig("ranges", 50)
        for name in ("front", "back", "left", "right", "up", "zrange"):
            conf.add_variable(f"range.{name}")
        conf.add_variable("pm.vbat")
        conf.add_variable("supervisor.info")
        with SyncLogger(scf, conf) as logger:
            ts, data, _ = within(5.0, lambda: next(logger))
            ts2, _, _ = within(5.0, lambda: next(logger))
        assert data["range.front"] == 1234
        assert data["range.back"] >= 8000
        assert data["range.left"] == 500
        assert data["range.zrange"] == 250
        assert 3.0 < data["pm.vbat"] < 4.5
        assert data["supervisor.info"] & 0x01  # can be armed (mocap flowing)
        assert 30 <= ts2 - ts <= 90  # vehicle-clock ms at the 50 ms period
    finally:
        within(5.0, scf.close_link)


def _raw_log_request(cf: Crazyflie, payload: bytes) -> tuple[int, ...]:
    replies: Queue[tuple[int, ...]] = Queue()

    def on_packet(pk: Any) -> None:
        if pk.channel == 1 and pk.data[0] == payload[0]:
            replies.put(tuple(pk.data))

    cf.add_port_callback(5, on_packet)
    pk = CRTPPacket()
    pk.set_header(5, 1)
    pk.data = payload
    cf.send_packet(pk)
    try:
        return replies.get(timeout=3.0)
    finally:
        cf.remove_port_callback(5, on_packet)


def test_log_block_limits_and_errors_as_firmware(bare: Any) -> None:
    _ap, server, _loop = bare
    scf = connect(server.endpoint, Crazyflie())
    try:
        cf = scf.cf
        ident = cf.log.toc.get_element_id("stateEstimate.x")
        floats7 = b"".join(struct.pack("<BH", 0x77, ident) for _ in range(7))  # 28 bytes
        assert _raw_log_request(cf, b"\x06\x33" + floats7) == (6, 0x33, errno.E2BIG)
        floats6 = b"".join(struct.pack("<BH", 0x77, ident) for _ in range(6))  # 24 bytes
        assert _raw_log_request(cf, b"\x06\x33" + floats6) == (6, 0x33, 0)
        assert _raw_log_request(cf, b"\x06\x33" + floats6) == (6, 0x33, errno.EEXIST)
        assert _raw_log_request(cf, b"\x07\x33" + floats6[:3]) == (7, 0x33, errno.E2BIG)
        assert _raw_log_request(cf, b"\x06\x34" + struct.pack("<BH", 7, 999)) == (
            6,
            0x34,
            errno.ENOENT,
        )
        assert _raw_log_request(cf, b"\x03\x35\x0a") == (3, 0x35, errno.ENOENT)
        assert _raw_log_request(cf, b"\x04\x33") == (4, 0x33, 0)
        assert _raw_log_request(cf, b"\x02\x33") == (2, 0x33, 0)
        assert _raw_log_request(cf, b"\x02\x33") == (2, 0x33, errno.ENOENT)
    finally:
        within(5.0, scf.close_link)


def test_supervisor_arming_and_state_bitfield(bare: Any) -> None:
    ap, server, _loop = bare
    scf = connect(server.endpoint, Crazyflie())
    try:
        cf = scf.cf
        assert within(3.0, lambda: cf.supervisor.can_be_armed)
        cf.supervisor.send_arming_request(True)
        deadline = time.monotonic() + 3.0
        while not ap.armed and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ap.armed
        time.sleep(0.15)  # past cflib's 100 ms bitfield cache
        assert within(3.0, lambda: cf.supervisor.is_armed)
        cf.supervisor.send_arming_request(False)
        time.sleep(0.2)
        assert not ap.armed
    finally:
        within(5.0, scf.close_link)


class SimThread:
    """The whole Simulator in a background thread at real time (cflib's helpers sleep in
    wall-clock time, and the firmware's setpoint watchdog counts vehicle time)."""

    def __init__(self, poles: list[tuple[float, float]]) -> None:
        from flightstack.core.types import Pose
        from sim_hil.simulator import SimConfig, Simulator
        from sim_hil.world import World

        world = World(
            10.0, np.array(poles, dtype=float), 0.1, Pose(0.0, 0.0, 0.0), "default", "low"
        )
        config = SimConfig(autopilot=AutopilotKind.CRAZYFLIE)
        self.sim = Simulator(world, config, np.random.default_rng(11))
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=lambda: self.sim.run(1.0, stop_event=self._stop), daemon=True
        )

    def __enter__(self) -> SimThread:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.sim.close()


def _near(sim: Any, xyz: tuple[float, float, float], tol: float) -> bool:
    s = sim.state
    return bool(math.dist((s.x, s.y, s.z), xyz) < tol)


def _ranges_match_ground_truth(scf: SyncCrazyflie) -> None:
    conf = LogConfig("multiranger", 100)  # cflib's Multiranger period
    for name in ("front", "back", "left", "right", "up", "zrange"):
        conf.add_variable(f"range.{name}")
    samples = []
    with SyncLogger(scf, conf) as logger:
        for _ in range(8):
            samples.append(within(5.0, lambda: next(logger))[1])
    front = np.mean([s["range.front"] for s in samples])
    left = np.mean([s["range.left"] for s in samples])
    # Poles of radius 0.1 m at (2, 0) and (0, 1.5); the vehicle sits at the origin facing +x.
    assert abs(front - 1900) < 40
    assert abs(left - 1400) < 40
    assert all(s["range.back"] >= 8000 and s["range.right"] >= 8000 for s in samples)
    assert all(s["range.up"] >= 8000 for s in samples)
    assert all(s["range.zrange"] < 30 for s in samples)  # on the ground


def test_cflib_ranges_hl_commander_and_motion_commander_flight() -> None:
    from cflib.positioning.motion_commander import MotionCommander
    from cflib.positioning.position_hl_commander import PositionHlCommander

    init_cflib()
    with SimThread([(2.0, 0.0), (0.0, 1.5)]) as st:
        server = CrtpServer(st.sim.autopilot, "127.0.0.1", 0, st.sim.server_rng())
        st.sim.add_server(server)
        scf = connect(server.endpoint, Crazyflie())
        try:
            _ranges_match_ground_truth(scf)
            with PositionHlCommander(
                scf,
                default_height=0.5,
                default_velocity=0.5,
                controller=PositionHlCommander.CONTROLLER_PID,
            ) as pc:
                assert _near(st.sim, (0.0, 0.0, 0.5), 0.1)
                pc.go_to(0.5, -0.5)
                time.sleep(0.3)
                assert _near(st.sim, (0.5, -0.5, 0.5), 0.1)
            time.sleep(0.5)
            assert st.sim.state.z < 0.05
            x0 = st.sim.state.x
            with MotionCommander(scf, default_height=0.3) as mc:
                time.sleep(0.3)
                assert abs(st.sim.state.z - 0.3) < 0.1
                mc.forward(0.3)
                time.sleep(0.3)
                assert abs(st.sim.state.x - (x0 + 0.3)) < 0.1
            time.sleep(0.5)
            assert st.sim.state.z < 0.05
            _emergency_stop_in_the_air(scf, st)
        finally:
            within(5.0, scf.close_link)
    assert not st.sim.collisions or st.sim.collisions[-1].kind == "ground"
    print("cflib sent:", sorted(server.received.items()))


def _emergency_stop_in_the_air(scf: SyncCrazyflie, st: SimThread) -> None:
    scf.cf.high_level_commander.takeoff(0.3, 1.0)
    time.sleep(1.5)
    assert st.sim.state.z > 0.2
    pk = CRTPPacket()
    pk.set_header(6, 1)  # localization port, generic channel: EMERGENCY_STOP
    pk.data = b"\x03"
    scf.cf.send_packet(pk)
    time.sleep(1.0)
    assert st.sim.state.z < 0.05  # motors cut: it dropped


def _record_calls(
    ap: Autopilot, names: tuple[str, ...]
) -> list[tuple[str, tuple[Any, ...], dict[str, Any]]]:
    calls: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []
    for name in names:
        original = getattr(ap, name)

        def spy(*args: Any, _name: str = name, _orig: Any = original, **kwargs: Any) -> Any:
            calls.append((_name, args, kwargs))
            return _orig(*args, **kwargs)

        setattr(ap, name, spy)
    return calls


def test_commander_setpoints_and_extpos_reach_the_autopilot_in_si_units(bare: Any) -> None:
    ap, server, loop = bare
    names = (
        "set_position_target",
        "set_velocity_target",
        "stop_motors",
        "notify_setpoint_stop",
        "external_pose",
    )
    scf = connect(server.endpoint, Crazyflie())
    try:
        with loop.lock:
            calls = _record_calls(ap, names)
        cf = scf.cf
        cf.commander.send_position_setpoint(1.0, -2.0, 0.5, 90.0)
        cf.commander.send_velocity_world_setpoint(0.1, 0.2, -0.3, 45.0)
        cf.commander.send_hover_setpoint(0.5, 0.0, -30.0, 0.4)
        cf.commander.send_stop_setpoint()
        cf.commander.send_notify_setpoint_stop(250)
        cf.extpos.send_extpos(0.25, 0.5, 0.75)
        cf.extpos.send_extpose(0.25, 0.5, 0.75, 0.0, 0.0, 0.7071068, 0.7071068)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and (
            sum(c[0] == "external_pose" and c[1][0] == 0.25 for c in calls) < 2
        ):
            time.sleep(0.01)
    finally:
        within(5.0, scf.close_link)
    by_name = {name: (args, kwargs) for name, args, kwargs in calls}
    assert by_name["set_position_target"][0] == pytest.approx((1.0, -2.0, 0.5, math.pi / 2))
    hover = [c for c in calls if c[0] == "set_velocity_target"]
    assert hover[0][1] == pytest.approx((0.1, 0.2, -0.3, math.radians(45.0)))
    # hover: body-frame velocity, rotated by the vehicle's yaw (0 here); absolute height
    assert hover[1][1] == pytest.approx((0.5, 0.0, 0.0, math.radians(-30.0)), abs=1e-6)
    assert hover[1][2] == {"hold_z_m": pytest.approx(0.4)}
    assert by_name["notify_setpoint_stop"][0] == (250,)
    poses = [c[1] for c in calls if c[0] == "external_pose" and c[1][0] == 0.25]  # not mocap
    assert poses[0][:3] == pytest.approx((0.25, 0.5, 0.75))
    assert poses[0][3] is None
    assert poses[1] == pytest.approx((0.25, 0.5, 0.75, math.pi / 2), abs=1e-5)
    assert "stop_motors" in by_name
