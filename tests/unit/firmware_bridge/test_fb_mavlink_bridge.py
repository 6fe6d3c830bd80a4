"""MavlinkVehicle against a small scripted autopilot peer on loopback (pymavlink on both ends).

The peer is deliberately dumb: it streams a fixed state, answers commands from a table, and
records what it got, so each test can check one behaviour of the bridge (including faults:
no heartbeat, closed port, refused arm, link lost mid-flight, signing).
"""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from firmware_bridge.mavlink.vehicle import MavlinkVehicle
from flightstack.core.errors import CommandRejected, LinkTimeout
from flightstack.core.types import Pose, Setpoint
from flightstack.transport import ConnectFailed, LinkEventKind, LinkLost, LinkState

M = mavlink2


class _Peer:
    """A fake autopilot: ArduPilot (GUIDED) or PX4 flavour, refusing arm when told to."""

    def __init__(
        self,
        px4: bool = False,
        refuse_arm: str | None = None,
        key: bytes | None = None,
        boot_offset_s: float = 0.0,
        time_scale: float = 1.0,
        lose_takeoff_ack: bool = False,
        takeoff_climbs: bool = True,
    ):
        self.boot_offset_s = boot_offset_s
        self.time_scale = time_scale  # vehicle seconds per host second (a fast SITL)
        # The first NAV_TAKEOFF is taken but its ACK lost; a retry meets "already flying".
        self.lose_takeoff_ack = lose_takeoff_ack
        self.takeoff_climbs = takeoff_climbs  # whether that first take-off leaves the ground
        self.taking_off = False
        self.takeoff_host_s: list[float] = []
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.005)
        self.port = self.sock.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.mav = M.MAVLink(self, 1, 1)
        self.parser = M.MAVLink(None, 1, 1)
        if key is not None:
            for m in (self.mav, self.parser):
                m.signing.secret_key, m.signing.sign_outgoing, m.signing.link_id = key, True, 0
                m.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
        self.px4, self.refuse_arm = px4, refuse_arm
        self.custom_mode = (4 << 16) | (3 << 24) if px4 else 4
        self.armed = False
        self.silent = threading.Event()
        self.stop = threading.Event()
        self.got: Counter[str] = Counter()
        self.log: list[tuple[str, Any]] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def write(self, data: bytes) -> None:
        if self.client is not None:
            self.sock.sendto(data, self.client)

    def _run(self) -> None:
        t0 = time.monotonic()
        next_hb = next_tm = 0.0
        while not self.stop.is_set():
            self._receive()
            now = time.monotonic()
            if self.silent.is_set() or self.client is None:
                continue
            boot_ms = int(((now - t0) * self.time_scale + self.boot_offset_s) * 1000)
            if now >= next_hb:
                next_hb = now + 0.2
                self._heartbeat()
                self.mav.sys_status_send(0, 0, 0, 0, 12600, 0, 80, 0, 0, 0, 0, 0, 0)
            if now >= next_tm:
                next_tm = now + 0.02
                self.mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                self.mav.local_position_ned_send(boot_ms, 1.0, 2.0, -0.5, 0.0, 0.0, 0.0)
                self.mav.distance_sensor_send(boot_ms, 2, 400, 150, 0, 0, 0, 0)
                self.mav.distance_sensor_send(boot_ms, 2, 400, 401, 0, 1, 6, 0)
                if self.lose_takeoff_ack:
                    landed = M.MAV_LANDED_STATE_TAKEOFF if self.taking_off else (
                        M.MAV_LANDED_STATE_ON_GROUND)  # fmt: skip
                    self.mav.extended_sys_state_send(0, landed)

    def _heartbeat(self) -> None:
        ap = M.MAV_AUTOPILOT_PX4 if self.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        )
        self.mav.heartbeat_send(
            M.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, M.MAV_STATE_ACTIVE
        )

    def _receive(self) -> None:
        try:
            data, addr = self.sock.recvfrom(4096)
        except (TimeoutError, BlockingIOError):
            return
        self.client = addr
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                self.got["BAD_DATA"] += 1
                continue
            self.got[msg.get_type()] += 1
            self.log.append((msg.get_type(), msg))
            if msg.get_type() == "COMMAND_LONG" and not self.silent.is_set():
                self._command(msg)

    def _command(self, msg: Any) -> None:
        result = M.MAV_RESULT_ACCEPTED
        if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1.0:
            if self.refuse_arm:
                self.mav.statustext_send(M.MAV_SEVERITY_CRITICAL, self.refuse_arm.encode())
                result = M.MAV_RESULT_FAILED
            else:
                self.armed = True
        elif msg.command == M.MAV_CMD_DO_SET_MODE:
            self.custom_mode = (
                int(msg.param2) if not self.px4 else int(msg.param2) << 16 | int(msg.param3) << 24
            )
        elif msg.command == M.MAV_CMD_NAV_TAKEOFF:
            self.mav.home_position_send(0, 0, 488_000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
            self.takeoff_host_s.append(time.monotonic())
            if self.lose_takeoff_ack:
                if len(self.takeoff_host_s) == 1:
                    self.taking_off = self.takeoff_climbs
                    return  # taken; the ACK is lost on the way
                result = M.MAV_RESULT_FAILED  # ArduCopter: can't take off again
        self.mav.command_ack_send(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._heartbeat()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


@pytest.fixture
def peer() -> Iterator[_Peer]:
    p = _Peer()
    yield p
    p.close()


def _connect(peer: _Peer, **opts: Any) -> MavlinkVehicle:
    v = MavlinkVehicle(f"udpout:127.0.0.1:{peer.port}", heartbeat_timeout_s=0.6,
                       min_silence_host_s=0.3, **opts)  # fmt: skip
    v.connect(timeout_s=3.0)
    return v


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_no_heartbeat_times_out_with_a_clear_message() -> None:
    v = MavlinkVehicle(f"udpin:127.0.0.1:{_free_port(socket.SOCK_DGRAM)}")
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout, match=r"no HEARTBEAT from a vehicle within 0\.5 s"):
        v.connect(timeout_s=0.5)
    assert time.monotonic() - t0 < 1.5


def test_closed_tcp_port_fails_fast() -> None:
    v = MavlinkVehicle(f"tcp:127.0.0.1:{_free_port(socket.SOCK_STREAM)}")
    t0 = time.monotonic()
    with pytest.raises(ConnectFailed, match="cannot open"):
        v.connect(timeout_s=2.0)
    assert time.monotonic() - t0 < 1.0


def test_connect_identifies_requests_rates_and_reads_telemetry(peer: _Peer) -> None:
    v = _connect(peer)
    try:
        assert v.info.autopilot == "ardupilot"
        deadline = time.monotonic() + 2.0
        while v.telemetry.ranges() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        pose, scan = v.telemetry.pose(), v.telemetry.ranges()
        assert pose is not None
        assert (pose.x, pose.y, pose.z) == pytest.approx((2.0, 1.0, 0.5))
        assert scan is not None
        assert scan.angles_rad.tolist() == pytest.approx([0.0, 1.5707963])  # front, left (YAW_270)
        assert scan.hit.tolist() == [True, False]
        assert scan.ranges_m[0] == pytest.approx(1.5)
        intervals = [m for k, m in peer.log if k == "COMMAND_LONG" and m.command == 511]
        assert {int(m.param1) for m in intervals} >= {30, 32, 132}  # ATTITUDE, LOCAL_POS, DIST
        heartbeats = [m for k, m in peer.log if k == "HEARTBEAT"]
        assert heartbeats[0].type == M.MAV_TYPE_ONBOARD_CONTROLLER
        assert heartbeats[0].get_srcComponent() == 191
        battery = v.telemetry.battery()
        assert battery is not None
        assert battery.voltage_v == pytest.approx(12.6)
    finally:
        v.close()


def test_refused_arm_carries_the_statustext_and_result() -> None:
    peer = _Peer(refuse_arm="PreArm: Need Position Estimate")
    v = _connect(peer)
    try:
        with pytest.raises(CommandRejected) as info:
            v.action.arm(timeout_s=2.0)
        assert "PreArm: Need Position Estimate" in info.value.reason
        assert "MAV_RESULT_FAILED" in info.value.reason
    finally:
        v.close()
        peer.close()


def test_link_lost_mid_flight_then_reconnect(peer: _Peer) -> None:
    v = _connect(peer)
    try:
        v.action.arm(timeout_s=2.0)
        v.offboard.start(Setpoint(0.0, 0.0, 1.0), timeout_s=2.0)
        peer.silent.set()
        t0 = time.monotonic()
        while v.link.status().state is not LinkState.LOST and time.monotonic() - t0 < 3.0:
            time.sleep(0.02)
        assert v.link.status().state is LinkState.LOST
        assert time.monotonic() - t0 < 2.0
        assert any(e.kind is LinkEventKind.LOST for e in v.link.poll_events())
        with pytest.raises(LinkLost, match="link lost"):
            v.offboard.send(Setpoint(0.0, 0.0, 1.0))
        with pytest.raises(LinkLost):
            v.action.land()
        peer.silent.clear()
        t1 = time.monotonic()
        while v.link.status().state is LinkState.LOST and time.monotonic() - t1 < 3.0:
            time.sleep(0.02)
        assert any(e.kind is LinkEventKind.RECONNECTED for e in v.link.poll_events())
    finally:
        v.close()


def test_px4_offboard_streams_setpoints_before_the_mode_switch() -> None:
    peer = _Peer(px4=True)
    v = _connect(peer, px4_prestream_s=0.3)
    try:
        v.offboard.start(Setpoint(0.0, 0.0, 1.0), timeout_s=2.0)
        kinds = [
            (k, m) for k, m in peer.log if k in ("SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG")
        ]
        first_mode = next(
            i for i, (k, m) in enumerate(kinds) if k == "COMMAND_LONG" and m.command == 176
        )
        assert sum(k == "SET_POSITION_TARGET_LOCAL_NED" for k, _ in kinds[:first_mode]) >= 5
        assert v.state.mode == "OFFBOARD"
        sent = peer.got["SET_POSITION_TARGET_LOCAL_NED"]
        v.offboard.send(Setpoint(1.0, 0.0, 1.0))
        deadline = time.monotonic() + 1.0
        while peer.got["SET_POSITION_TARGET_LOCAL_NED"] == sent and time.monotonic() < deadline:
            time.sleep(0.005)
        target = [m for k, m in peer.log if k == "SET_POSITION_TARGET_LOCAL_NED"][-1]
        assert (target.x, target.y, target.z) == pytest.approx((0.0, 1.0, -1.0))
    finally:
        v.close()
        peer.close()


def test_mocap_goes_out_with_an_ekf_origin_when_there_is_no_gps(peer: _Peer) -> None:
    v = _connect(peer)
    try:
        v.mocap.send_external_pose(Pose(1.0, 2.0, 0.5, yaw=0.0))
        time.sleep(0.1)
        assert peer.got["SET_GPS_GLOBAL_ORIGIN"] == 1
        mocap = [m for k, m in peer.log if k == "ATT_POS_MOCAP"][-1]
        assert (mocap.x, mocap.y, mocap.z) == pytest.approx((2.0, 1.0, -0.5))
    finally:
        v.close()


def test_signed_link(tmp_path: Path) -> None:
    key = bytes(range(1, 33))
    key_file = tmp_path / "mav.key"
    key_file.write_text(key.hex())
    peer = _Peer(key=key)
    v = _connect(peer, signing_key_file=key_file)
    try:
        signed = [m for _, m in peer.log]
        assert signed
        assert all(m.get_signed() for m in signed)
        assert peer.got["BAD_DATA"] == 0
    finally:
        v.close()
        peer.close()


class _TcpPeer:
    """A TCP autopilot that sends HEARTBEATs, hangs up on request and accepts again."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(0.05)
        self.port = self.server.getsockname()[1]
        self.hang_up = threading.Event()
        self.stop = threading.Event()
        self.accepted = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            self.accepted += 1
            self._serve(conn)

    def _serve(self, conn: socket.socket) -> None:
        mav = M.MAVLink(conn.makefile("wb", buffering=0), 1, 1)
        with conn:
            while not (self.stop.is_set() or self.hang_up.is_set()):
                try:
                    mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)  # fmt: skip
                except OSError:
                    return
                time.sleep(0.05)
        self.hang_up.clear()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.server.close()


def test_tcp_link_is_reopened_after_the_vehicle_hangs_up() -> None:
    peer = _TcpPeer()
    v = MavlinkVehicle(f"tcp:127.0.0.1:{peer.port}", reconnect_period_s=0.2,
                       heartbeat_timeout_s=0.6, min_silence_host_s=0.3)  # fmt: skip
    try:
        v.connect(timeout_s=3.0)
        peer.hang_up.set()
        deadline = time.monotonic() + 5.0
        kinds: list[LinkEventKind] = []
        while LinkEventKind.RECONNECTED not in kinds and time.monotonic() < deadline:
            kinds += [e.kind for e in v.link.poll_events()]
            time.sleep(0.02)
        assert LinkEventKind.LOST in kinds
        assert LinkEventKind.RECONNECTED in kinds
        assert peer.accepted == 2
        assert v.link.status().state is LinkState.CONNECTED
    finally:
        v.close()
        peer.close()


def test_ardupilot_hold_stays_in_guided_at_the_current_position(peer: _Peer) -> None:
    # Real ArduCopter's LOITER flies the RC sticks: with none (or SITL's default RC, throttle
    # at its minimum) it descends, so the bridge holds in GUIDED where the vehicle is.
    v = _connect(peer)
    try:
        deadline = time.monotonic() + 3.0
        while v.telemetry.pose() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        peer.custom_mode = 0  # STABILIZE
        deadline = time.monotonic() + 3.0
        while v.state.snapshot_mode()[0] != "STABILIZE" and time.monotonic() < deadline:
            time.sleep(0.01)
        v.action.hold(timeout_s=3.0)
        time.sleep(0.1)
        modes = [int(m.param2) for k, m in peer.log if k == "COMMAND_LONG" and
                 m.command == M.MAV_CMD_DO_SET_MODE]  # fmt: skip
        assert modes == [4]  # GUIDED, never LOITER (5)
        target = [m for k, m in peer.log if k == "SET_POSITION_TARGET_LOCAL_NED"][-1]
        assert (target.x, target.y, target.z) == pytest.approx((1.0, 2.0, -0.5))
        assert (target.vx, target.vy, target.vz) == (0.0, 0.0, 0.0)
    finally:
        v.close()


def test_external_poses_are_stamped_on_the_vehicle_clock() -> None:
    # ArduPilot's jitter filter assumes the sender's clock runs at its rate: host stamps made
    # a 10x SITL see every pose 500 ms old. A vehicle booted 100 s ago gets stamps near 100 s.
    p = _Peer(boot_offset_s=100.0)
    v = _connect(p)
    try:
        time.sleep(0.3)
        v.mocap.send_external_pose(Pose(1.0, 2.0, 0.5, yaw=0.0))
        time.sleep(0.1)
        mocap = [m for k, m in p.log if k == "ATT_POS_MOCAP"][-1]
        assert 100.0 < mocap.time_usec / 1e6 < 110.0
    finally:
        v.close()
        p.close()


def test_a_lost_takeoff_ack_is_retried_in_vehicle_time_and_already_flying_counts() -> None:
    # A SITL vehicle at 10x: the retry comes after command_retry_s of *vehicle* time (0.1 s
    # of host time, not 1 s: 10 vehicle seconds, when ArduCopter disarms an idle vehicle),
    # and its refusal, with the vehicle reporting TAKEOFF, is the take-off done.
    peer = _Peer(time_scale=10.0, lose_takeoff_ack=True)
    v = _connect(peer)
    try:
        time.sleep(1.0)  # the link clock measures the rate
        v.action.takeoff(1.0, timeout_s=5.0)
        assert len(peer.takeoff_host_s) == 2
        gap = peer.takeoff_host_s[1] - peer.takeoff_host_s[0]
        assert 0.05 < gap < 0.4
    finally:
        v.close()
        peer.close()


def test_a_refused_retry_while_still_on_the_ground_is_a_refusal() -> None:
    peer = _Peer(lose_takeoff_ack=True, takeoff_climbs=False)
    v = _connect(peer)
    try:
        with pytest.raises(CommandRejected, match="takeoff"):
            v.action.takeoff(1.0, timeout_s=4.0)
        assert len(peer.takeoff_host_s) == 2
    finally:
        v.close()
        peer.close()
