"""The emulator's MAVLink endpoint against pymavlink's own client (mavutil) on loopback.

Protocol tests drive the real ``Autopilot`` in lockstep without physics (the test advances the
vehicle clock and polls the server); the flight test runs the whole ``Simulator``.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from sim_hil.autopilot import Autopilot, AutopilotKind, Mode
from sim_hil.servers import mavlink_codec as codec
from sim_hil.servers.mavlink_server import MavlinkServer

mavutil.set_dialect("ardupilotmega")
M = mavutil.mavlink
pytestmark = pytest.mark.sil
KEY = bytes(range(32))


class Lockstep:
    """The vehicle clock advanced by the test; every step ticks the autopilot and polls."""

    def __init__(self, ap: Autopilot, server: MavlinkServer, mocap: bool = True) -> None:
        self.ap, self.server, self.t, self.mocap = ap, server, 0.0, mocap

    def step(self, n: int = 1, dt: float = 0.01) -> None:
        for _ in range(n):
            self.t += dt
            self.ap.tick(self.t)
            if self.mocap:
                self.ap.external_pose(0.0, 0.0, 0.0, 0.0)
            self.server.poll(self.t)


class Client:
    """A pymavlink GCS (sysid 255, compid 190) talking to the server's udpin port."""

    def __init__(self, port: int, loop: Lockstep, key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.loop = loop
        self.seen: Counter[str] = Counter()
        self.history: list[Any] = []
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def messages(self) -> Iterator[Any]:
        while (msg := self.conn.recv_msg()) is not None:
            self.seen[msg.get_type()] += 1
            self.history.append(msg)
            yield msg

    def wait(
        self, mtype: str, cond: Callable[[Any], bool] = lambda m: True, steps: int = 300
    ) -> Any:
        for _ in range(steps):
            self.loop.step()
            time.sleep(0.0005)
            for msg in self.messages():
                if msg.get_type() == mtype and cond(msg):
                    return msg
        raise AssertionError(f"no {mtype} within {steps} steps; seen {dict(self.seen)}")

    def command(self, cmd: int, *params: float) -> Any:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)

    def close(self) -> None:
        self.conn.close()


def _setup(
    kind: AutopilotKind = AutopilotKind.ARDUCOPTER,
    key: bytes | None = None,
    client_key: bytes | None = None,
) -> tuple[Autopilot, MavlinkServer, Lockstep, Client]:
    ap = Autopilot(kind)
    server = MavlinkServer(ap, "udpin:127.0.0.1:0", np.random.default_rng(1), signing_key=key)
    loop = Lockstep(ap, server)
    port = int(server.endpoint.rsplit(":", 1)[1])
    return ap, server, loop, Client(port, loop, client_key)


@pytest.fixture
def link() -> Iterator[tuple[Autopilot, MavlinkServer, Lockstep, Client]]:
    ap, server, loop, client = _setup()
    yield ap, server, loop, client
    client.close()
    server.close()


def test_heartbeat_identifies_an_arducopter_booted_in_stabilize(link: Any) -> None:
    _ap, _server, _loop, client = link
    hb = client.wait("HEARTBEAT")
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 0  # STABILIZE: real ArduCopter boots in it (4.7 SITL), not GUIDED
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert client.conn.flightmode == "STABILIZE"
    assert hb.get_header().mlen
    assert client.conn.WIRE_PROTOCOL_VERSION == "2.0"


def test_px4_kind_packs_main_and_sub_mode() -> None:
    _ap, server, _loop, client = _setup(AutopilotKind.PX4)
    try:
        hb = client.wait("HEARTBEAT")
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert (hb.custom_mode >> 16) & 0xFF == codec.PX4_MAIN_POSCTL
        assert client.conn.flightmode == "POSCTL"
    finally:
        client.close()
        server.close()


def test_px4_integer_params_travel_bytewise() -> None:
    ap, server, _loop, client = _setup(AutopilotKind.PX4)
    try:
        client.conn.mav.param_request_read_send(1, 1, b"MAV_SYS_ID", -1)
        value = client.wait("PARAM_VALUE", lambda m: m.param_id == "MAV_SYS_ID")
        assert value.param_type == M.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 1
        raw = struct.unpack("<f", struct.pack("<i", 4))[0]  # default is 3
        client.conn.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", raw, M.MAV_PARAM_TYPE_INT32)
        client.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT")
        assert ap.params.get("COM_OBL_RC_ACT") == 4
    finally:
        client.close()
        server.close()


def test_streams_follow_vehicle_clock_and_set_message_interval(link: Any) -> None:
    _ap, _server, loop, client = link
    client.wait("HEARTBEAT")
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert ack.target_system == 255
    list(client.messages())
    client.seen.clear()
    loop.step(100)  # 1 s of vehicle time
    time.sleep(0.05)
    list(client.messages())
    assert 45 <= client.seen["ATTITUDE"] <= 52
    assert 1 <= client.seen["HEARTBEAT"] <= 2
    assert client.seen["DISTANCE_SENSOR"] == 0  # no readings set on this bare autopilot
    client.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    assert client.wait("MESSAGE_INTERVAL").interval_us == 20_000
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    list(client.messages())
    client.seen.clear()
    loop.step(50)
    time.sleep(0.05)
    list(client.messages())
    assert client.seen["ATTITUDE"] == 0
    assert client.seen["LOCAL_POSITION_NED"] >= 4


def test_commands_are_acked_to_sender_unknown_unsupported(link: Any) -> None:
    _ap, server, _loop, client = link
    ack = client.command(31999)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert server.stats["unsupported_command"] == 1
    ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ver = client.wait("AUTOPILOT_VERSION")
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    ):
        assert ver.capabilities & bit
    ack = client.command(M.MAV_CMD_GET_HOME_POSITION)
    home = client.wait("HOME_POSITION")
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert home.latitude == round(47.397742e7)


def test_arming_refusal_gives_reason_then_arm_and_disarm(link: Any) -> None:
    _ap, _server, loop, client = link
    loop.mocap = False
    loop.step(200)  # 2 s without mocap: position invalid
    sys_status = client.wait("SYS_STATUS")
    assert not sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    ack = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_FAILED
    texts = [m.text for m in client.history if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("PreArm") and "position" in t for t in texts), texts
    loop.mocap = True
    client.wait(
        "SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    )
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    client.wait("HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    client.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 7).result == M.MAV_RESULT_DENIED


def test_mode_changes_by_command_and_set_mode(link: Any) -> None:
    ap, _server, loop, client = link
    ack = client.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.STABILIZE
    client.wait("HEARTBEAT", lambda m: m.custom_mode == 0)
    assert client.conn.flightmode == "STABILIZE"
    ack = client.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 77)
    assert ack.result == M.MAV_RESULT_DENIED
    # GUIDED needs a position estimate: stop the mocap feed until it times out.
    loop.mocap = False
    loop.step(200)
    client.conn.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    ack = client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_FAILED
    assert ap.mode is Mode.STABILIZE
    texts = [m.text for m in client.history if m.get_type() == "STATUSTEXT"]
    assert any("requires position" in t for t in texts), texts
    loop.mocap = True
    loop.step(20)
    client.conn.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    ack = client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.GUIDED


def test_parameter_protocol(link: Any) -> None:
    ap, server, _loop, client = link
    client.conn.mav.param_request_list_send(1, 1)
    names = set()
    for _ in range(len(ap.params)):
        names.add(client.wait("PARAM_VALUE").param_id)
    assert "WPNAV_SPEED" in names
    assert len(names) == len(ap.params)
    client.conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", 150.0, M.MAV_PARAM_TYPE_REAL32)
    value = client.wait("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED")
    assert value.param_value == 150.0
    assert ap.params.get("WPNAV_SPEED") == 150.0
    client.conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", 1e9, M.MAV_PARAM_TYPE_REAL32)
    value = client.wait("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED")
    assert value.param_value == 150.0
    assert server.stats["param_refused"] == 1
    client.conn.mav.param_request_read_send(1, 1, b"", 0)
    value = client.wait("PARAM_VALUE", lambda m: m.param_index == 0)
    assert value.param_id == ap.params.names()[0]
    assert value.param_count == len(ap.params)


def test_missions_ftp_timesync_origin(link: Any) -> None:
    _ap, _server, _loop, client = link
    client.conn.mav.mission_request_list_send(1, 1)
    assert client.wait("MISSION_COUNT").count == 0
    payload = struct.pack("<HBBBBBBI", 7, 0, 4, 0, 0, 0, 0, 0).ljust(251, b"\0")
    client.conn.mav.file_transfer_protocol_send(0, 1, 1, payload)
    nak = client.wait("FILE_TRANSFER_PROTOCOL")
    seq, _, opcode, size, req = struct.unpack_from("<HBBBB", bytes(nak.payload))
    assert (seq, opcode, size, req) == (8, 129, 1, 4)
    client.conn.mav.timesync_send(0, 123456)
    sync = client.wait("TIMESYNC")
    assert sync.ts1 == 123456
    assert sync.tc1 > 0
    client.conn.mav.set_gps_global_origin_send(1, 500_000_000, 100_000_000, 100_000)
    origin = client.wait("GPS_GLOBAL_ORIGIN")
    assert origin.latitude == 500_000_000
    gpi = client.wait("GLOBAL_POSITION_INT")
    assert abs(gpi.lat - 500_000_000) < 10
    assert gpi.alt == 100_000


def _spy(ap: Autopilot, names: tuple[str, ...]) -> list[tuple[str, tuple[Any, ...]]]:
    calls: list[tuple[str, tuple[Any, ...]]] = []
    for name in names:
        original = getattr(ap, name)

        def spy(*args: Any, _n: str = name, _o: Any = original, **kw: Any) -> Any:
            calls.append((_n, args))
            return _o(*args, **kw)

        setattr(ap, name, spy)
    return calls


def test_pose_inputs_targets_and_command_int_are_converted_to_enu(link: Any) -> None:
    ap, _server, loop, client = link
    loop.mocap = False
    calls = _spy(ap, ("external_pose", "set_velocity_target", "set_position_target", "set_home"))
    mav = client.conn.mav
    q_east = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # NED yaw +90 deg = east
    mav.att_pos_mocap_send(0, q_east, 1.0, 2.0, -0.5)
    mav.vision_position_estimate_send(0, 3.0, 4.0, -1.0, 0.0, 0.0, math.pi)
    vel_only = 0b110111000111
    mav.set_position_target_local_ned_send(
        0, 1, 1, 1, vel_only, 0, 0, 0, 1.0, 0, -0.5, 0, 0, 0, 0, 0
    )
    mav.system_time_send(1_700_000_000_000_000, 0)
    ack = None
    home = (round(47.397742e7) + 90, round(8.545594e7), 490_000)  # ~1 m north, 2 m up
    mav.command_int_send(1, 1, 0, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0, *home[:2], home[2] / 1e3)
    ack = client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_HOME)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    sys_time = client.wait("SYSTEM_TIME", lambda m: m.time_unix_usec > 0)
    assert sys_time.time_unix_usec >= 1_700_000_000_000_000
    poses = [args for name, args in calls if name == "external_pose"]
    assert poses[0] == pytest.approx((2.0, 1.0, 0.5, 0.0), abs=1e-6)  # ENU, yaw 0 = east
    assert poses[1] == pytest.approx((4.0, 3.0, 1.0, -math.pi / 2), abs=1e-6)  # south
    vel = [args for name, args in calls if name == "set_velocity_target"]
    assert vel[0] == pytest.approx((0.0, 1.0, 0.5, 0.0))  # 1 m/s north, 0.5 m/s up
    (hx, hy, hz) = next(args for name, args in calls if name == "set_home")
    assert (hx, hy, hz) == pytest.approx((0.0, 1.0, 2.0), abs=0.01)


def test_signing_rejects_unsigned_and_wrong_key() -> None:
    _ap, server, loop, client = _setup(key=KEY, client_key=KEY)
    try:
        hb = client.wait("HEARTBEAT")
        assert hb.get_signed()
        assert client.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        client.conn.disable_signing()
        client.conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        client.conn.setup_signing(bytes(32), sign_outgoing=True)
        client.conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        loop.step(20)
        assert server.stats["unsigned"] == 1
        assert server.stats["bad_signature"] == 1
        assert server.stats["unsupported_command"] == 1
    finally:
        client.close()
        server.close()


class _Faults:
    """Loses every incoming packet while ``lose`` is set, delays outgoing ones by 0.5 s."""

    def __init__(self) -> None:
        self.lose = True
        self.calls = 0

    def drop(self, rng: np.random.Generator) -> bool:
        self.calls += 1
        return self.lose and self.calls % 2 == 1  # rx is asked first in each exchange

    def delay_s(self) -> float:
        return 0.5


def test_link_faults_drop_and_delay_on_the_vehicle_clock() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    faults = _Faults()
    server = MavlinkServer(ap, "udpin:127.0.0.1:0", np.random.default_rng(9), faults)
    loop = Lockstep(ap, server)
    client = Client(int(server.endpoint.rsplit(":", 1)[1]), loop)
    try:
        loop.step(5)
        assert server.stats.get("fault_drop_rx", 0) >= 1  # the first heartbeat was lost
        faults.lose = False
        client.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = client.wait("HEARTBEAT")
        assert loop.t >= 0.5  # the first one (t = 0.01 s) was held back 0.5 s of vehicle time
        assert hb.type == M.MAV_TYPE_QUADROTOR
    finally:
        client.close()
        server.close()


def test_tcpin_endpoint_serves_a_tcp_ground_station() -> None:
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    server = MavlinkServer(ap, "tcpin:127.0.0.1:0", np.random.default_rng(4))
    loop = Lockstep(ap, server)
    port = int(server.endpoint.rsplit(":", 1)[1])
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
    try:
        conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        got: dict[str, Any] = {}
        for _ in range(300):
            loop.step()
            while (msg := conn.recv_msg()) is not None:
                got.setdefault(msg.get_type(), msg)
            if "HEARTBEAT" in got and "COMMAND_ACK" in got:
                break
            time.sleep(0.001)
        assert got["COMMAND_ACK"].result == M.MAV_RESULT_UNSUPPORTED
        assert got["HEARTBEAT"].autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    finally:
        conn.close()
        server.close()


def test_position_target_masks_and_frames_convert_ned_to_enu() -> None:
    here = (1.0, 2.0, 1.0, 0.0)  # ENU x, y, z, yaw (facing east)
    pos_only = 0b110111111000
    t = codec.decode_position_target(
        pos_only, codec.FRAME_LOCAL_NED, (3, 4, -2), (0, 0, 0), 0, 0, here
    )
    assert t.position_enu == (4, 3, 2)
    assert t.velocity_enu is None
    assert t.yaw_rad is None
    vel_yaw = 0b100111000111
    t = codec.decode_position_target(
        vel_yaw, codec.FRAME_BODY_NED, (0, 0, 0), (1, 0, 0), 0, 0, here
    )
    assert t.velocity_enu is not None
    assert t.yaw_rate_rad_s is None
    assert t.velocity_enu == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)  # body forward = east
    assert t.yaw_rad == pytest.approx(math.pi / 2)  # NED yaw 0 = north
    t = codec.decode_position_target(
        pos_only, codec.FRAME_LOCAL_OFFSET_NED, (1, 0, 0), (0,) * 3, 0, 0, here
    )
    assert t.position_enu == (1.0, 3.0, 1.0)
    with pytest.raises(codec.TargetRejectedError):
        codec.decode_position_target(0b110111111100, 1, (0, 0, 0), (0, 0, 0), 0, 0, here)
    with pytest.raises(codec.TargetRejectedError):
        codec.decode_position_target(pos_only, 1, (math.nan, 0, 0), (0, 0, 0), 0, 0, here)
    with pytest.raises(codec.TargetRejectedError):
        codec.decode_position_target(pos_only, 5, (0, 0, 0), (0, 0, 0), 0, 0, here)


class SimThread:
    """The whole Simulator running in a background thread at ``speedup`` x real time."""

    def __init__(
        self, kind: AutopilotKind, speedup: float, poles: list[tuple[float, float]]
    ) -> None:
        from flightstack.core.types import Pose
        from sim_hil.simulator import SimConfig, Simulator
        from sim_hil.world import World

        world = World(
            10.0,
            np.array(poles, dtype=float).reshape(-1, 2),
            0.1,
            Pose(0.0, 0.0, 0.0),
            "default",
            "low",
        )
        self.sim = Simulator(world, SimConfig(autopilot=kind), np.random.default_rng(7))
        self.speedup = speedup
        self._stop = __import__("threading").Event()
        self._thread = __import__("threading").Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        self.sim.run(self.speedup, stop_event=self._stop)

    def __enter__(self) -> SimThread:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.sim.close()


def free_udp_port() -> int:
    """An ephemeral UDP port (bind port 0, read it, release it for reuse)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class WallClient(Client):
    """A pymavlink GCS against a free-running simulator: waits are wall-clock bounded."""

    def __init__(self, port: int, listen: bool = False) -> None:
        mode = "udpin" if listen else "udpout"
        self.conn = mavutil.mavlink_connection(
            f"{mode}:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.seen = Counter()
        self.history = []
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait(
        self,
        mtype: str,
        cond: Callable[[Any], bool] = lambda m: True,
        steps: int = 0,
        timeout_s: float = 10.0,
    ) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            self.seen[msg.get_type()] += 1
            self.history.append(msg)
            if msg.get_type() == mtype and cond(msg):
                return msg
        raise AssertionError(f"no {mtype} within {timeout_s} s; seen {dict(self.seen)}")


def test_pymavlink_guided_arm_takeoff_goto_land_disarm() -> None:
    speedup = 4.0
    with SimThread(AutopilotKind.ARDUCOPTER, speedup, [(3.0, 0.0), (0.0, -2.5)]) as st:
        port = free_udp_port()  # the vehicle sends to a listening GCS, as SITL does
        client = WallClient(port, listen=True)
        server = MavlinkServer(st.sim.autopilot, f"udpout:127.0.0.1:{port}", st.sim.server_rng())
        st.sim.add_server(server)
        try:
            _fly_mission(client, st)
        finally:
            client.conn.close()
    assert not st.sim.collisions
    assert not st.sim.autopilot.crashed
    print("pymavlink sent:", sorted(server.received.items()))


def _fly_mission(client: WallClient, st: SimThread) -> None:
    conn = client.conn
    client.wait("HEARTBEAT")
    # ArduCopter boots in STABILIZE and refuses GUIDED ("requires position") until its
    # estimate is ready, as the real firmware does: a ground station asks again.
    deadline = time.monotonic() + 20.0
    while True:
        conn.set_mode("GUIDED")  # mavutil's ArduPilot path: MAV_CMD_DO_SET_MODE
        ack = client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
        if ack.result == 0 or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert ack.result == 0
    client.wait(
        "SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    )
    conn.arducopter_arm()
    ack = client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, 0, 0, 1.0)
    assert client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_NAV_TAKEOFF).result == 0
    client.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + 1.0) < 0.1, timeout_s=15.0)
    goal_ned = (0.8, 1.2, -1.0)  # 0.8 m north, 1.2 m east, 1 m up
    mask = 0b110111111000  # position only
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        conn.mav.set_position_target_local_ned_send(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *goal_ned, 0, 0, 0, 0, 0, 0, 0, 0
        )
        pos = client.wait("LOCAL_POSITION_NED", timeout_s=1.0)
        if math.dist((pos.x, pos.y, pos.z), goal_ned) < 0.1 and math.hypot(pos.vx, pos.vy) < 0.1:
            break
    else:
        raise AssertionError(f"never within 0.1 m of {goal_ned}: last {pos}")
    truth = st.sim.state
    assert math.dist((truth.x, truth.y, truth.z), (1.2, 0.8, 1.0)) < 0.15  # ENU ground truth
    att = client.wait("ATTITUDE")
    assert abs(att.yaw - math.pi / 2) < 0.1  # started facing east (ENU yaw 0) = NED yaw 90 deg
    gpi = client.wait("GLOBAL_POSITION_INT")
    assert abs(gpi.relative_alt - 1000) < 100
    assert abs(gpi.hdg - 9000) < 600
    odo = client.wait("ODOMETRY")
    assert math.dist((odo.x, odo.y, odo.z), goal_ned) < 0.15
    assert odo.frame_id == M.MAV_FRAME_LOCAL_NED
    conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    assert client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_NAV_LAND).result == 0
    client.wait(
        "EXTENDED_SYS_STATE",
        lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND,
        timeout_s=20.0,
    )
    hb = client.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == 9  # LAND, disarmed on touchdown as ArduCopter does


def _stream_until(
    client: WallClient,
    goal_ned: tuple[float, float, float],
    mtype: str,
    cond: Callable[[Any], bool],
    timeout_s: float = 15.0,
) -> Any:
    """Send a position setpoint every 20 ms (wall) while waiting, as an offboard computer does."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        client.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b100111111000, *goal_ned, 0, 0, 0, 0, 0, 0, 0, 0
        )
        msg = client.conn.recv_match(blocking=True, timeout=0.02)
        while msg is not None:
            client.history.append(msg)
            if msg.get_type() == mtype and cond(msg):
                return msg
            msg = client.conn.recv_match(blocking=False)
    texts = [m.text for m in client.history if m.get_type() == "STATUSTEXT"]
    last = [m for m in client.history if m.get_type() in ("LOCAL_POSITION_NED", "HEARTBEAT")][-2:]
    raise AssertionError(f"no {mtype} while streaming towards {goal_ned}: {last} {texts}")


def test_px4_offboard_needs_a_setpoint_stream_then_flies() -> None:
    # 1.5x: a 0.33 s stall of this thread would already be an offboard loss (COM_OF_LOSS_T).
    with SimThread(AutopilotKind.PX4, 1.5, [(3.0, 3.0)]) as st:
        server = MavlinkServer(st.sim.autopilot, "udpin:127.0.0.1:0", st.sim.server_rng())
        st.sim.add_server(server)
        client = WallClient(int(server.endpoint.rsplit(":", 1)[1]))
        try:
            client.wait("HEARTBEAT")
            client.conn.set_mode("OFFBOARD")  # mavutil's PX4 path: DO_SET_MODE main mode 6
            ack = client.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
            assert ack.result == M.MAV_RESULT_FAILED  # no offboard signal yet
            ground = (0.0, 0.0, 0.0)
            _stream_until(
                client,
                ground,
                "SYS_STATUS",
                lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
            )
            client.conn.set_mode("OFFBOARD")
            ack = _stream_until(client, ground, "COMMAND_ACK", lambda m: m.command == 176)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            client.conn.arducopter_arm()
            ack = _stream_until(client, ground, "COMMAND_ACK", lambda m: m.command == 400)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            goal = (0.5, -0.5, -1.0)
            pos = _stream_until(
                client, goal, "LOCAL_POSITION_NED", lambda m: math.dist((m.x, m.y, m.z), goal) < 0.1
            )
            hb = client.wait("HEARTBEAT")
            assert (hb.custom_mode >> 16) & 0xFF == codec.PX4_MAIN_OFFBOARD
            assert client.conn.flightmode == "OFFBOARD"
            assert pos.z < -0.9
            client.conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
            assert client.wait("COMMAND_ACK", lambda m: m.command == 21).result == 0
            client.wait(
                "HEARTBEAT",
                lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                timeout_s=20.0,
            )
        finally:
            client.conn.close()
    assert st.sim.state.z < 0.05
    assert not st.sim.collisions or st.sim.collisions[-1].kind == "ground"
