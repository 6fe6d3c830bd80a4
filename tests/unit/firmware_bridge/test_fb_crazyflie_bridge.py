"""CrazyflieVehicle checks that need no radio: pre-arm refusals, link-quality events, URIs."""

from __future__ import annotations

import math
import threading
import time
from unittest.mock import MagicMock

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.supervisor import Supervisor

from firmware_bridge.crazyflie.vehicle import CrazyflieVehicle, bound_latency_stop
from flightstack.core.errors import CommandRejected, LinkTimeout
from flightstack.core.types import Pose
from flightstack.transport import BatteryState, LinkEventKind, LinkLost, UnsupportedLink


def _connected(decks: dict[str, int | None], volts: float = 4.1) -> CrazyflieVehicle:
    v = CrazyflieVehicle("udp://127.0.0.1:19850")
    v.cf = MagicMock(spec=Crazyflie)
    v.cf.supervisor = MagicMock(spec=Supervisor)  # instance attributes are not on the class spec
    v._setup_done.set()  # as after cflib's fully_connected
    v.protocol_version = 12
    v.decks = decks
    v.supervisor_bits = 0b1  # can be armed
    v.store.set_battery(BatteryState(volts))
    return v


def test_arm_is_refused_without_the_multiranger_deck() -> None:
    v = _connected({"bcMultiranger": 0})
    with pytest.raises(CommandRejected, match=r"deck\.bcMultiranger = 0: deck not detected"):
        v.action.arm()
    v.cf.supervisor.send_arming_request.assert_not_called()
    assert "deck.bcMultiranger" in " ".join(v.link.readiness().waiting_for)


def test_arm_is_refused_on_a_low_battery() -> None:
    v = _connected({"bcMultiranger": 1}, volts=3.3)
    with pytest.raises(CommandRejected, match=r"battery 3\.30 V < 3\.50 V"):
        v.action.arm()


def test_supervisor_refusal_and_timeout() -> None:
    v = _connected({"bcMultiranger": 1})

    def refuse(do_arm: bool) -> None:
        v._on_supervisor(MagicMock(data=bytes([0x81, 0, 0])))

    v.cf.supervisor.send_arming_request.side_effect = refuse
    with pytest.raises(CommandRejected, match="supervisor refused arming"):
        v.action.arm(timeout_s=0.5)
    v.cf.supervisor.send_arming_request.side_effect = None
    with pytest.raises(LinkTimeout, match=r"no supervisor reply within 0\.2 s"):
        v.action.arm(timeout_s=0.2)


def test_link_quality_drops_become_events_and_loss_blocks_commands() -> None:
    v = _connected({"bcMultiranger": 1})
    v._on_quality(95.0)
    v._on_quality(40.0)
    v._on_quality(92.0)
    kinds = [e.kind for e in v.link.poll_events()]
    assert kinds == [LinkEventKind.QUALITY_LOW, LinkEventKind.QUALITY_RESTORED]
    v._on_lost("udp://127.0.0.1:19850", "Too many packets lost")
    assert [e.kind for e in v.link.poll_events()] == [LinkEventKind.LOST]
    with pytest.raises(LinkLost, match="Too many packets lost"):
        v.action.land()


def test_bad_crazyflie_uris() -> None:
    with pytest.raises(UnsupportedLink):
        CrazyflieVehicle("radio:0/80")
    with pytest.raises(UnsupportedLink, match="udp://HOST:PORT"):
        CrazyflieVehicle("udp://127.0.0.1")  # no port: refused before cflib sees it
    CrazyflieVehicle("udp://127.0.0.1:19850")  # the emulator's form is fine
    with pytest.raises(UnsupportedLink, match="unknown option"):
        CrazyflieVehicle("usb://0", colour="red")


def test_keepalive_resends_the_last_setpoint_at_rest_then_lets_the_watchdog_act() -> None:
    from firmware_bridge.crazyflie.config import CrazyflieConfig
    from flightstack.core.types import Setpoint

    cfg = CrazyflieConfig(keepalive_after_s=0.05, keepalive_max_s=0.4, keepalive_poll_s=0.005)
    v = CrazyflieVehicle("udp://127.0.0.1:19851", config=cfg)
    v.cf = MagicMock(spec=Crazyflie)
    v.cf.commander = MagicMock()  # an instance attribute, not on the class spec
    v._setup_done.set()
    v.protocol_version = 12
    v.supervisor_bits = 0b11  # can be armed, armed
    v.clock.stamp(10.0)  # one vehicle timestamp: the link clock runs from there
    moving = Setpoint(1.0, 2.0, 1.0, yaw=0.5, vx=0.8, vy=0.0)
    v.offboard.start(moving)
    v.cf.commander.send_full_state_setpoint.assert_called_once()
    time.sleep(0.25)  # the caller stalls: the keepalive re-sends, brought to rest
    resends = v.offboard.keepalive_resends
    assert resends >= 2
    x, y, z, yaw_deg = v.cf.commander.send_position_setpoint.call_args.args
    assert (x, y, z) == (1.0, 2.0, 1.0)
    assert yaw_deg == pytest.approx(math.degrees(0.5))
    time.sleep(0.5)  # past keepalive_max_s since the last real setpoint: silence
    settled = v.offboard.keepalive_resends
    time.sleep(0.15)
    assert v.offboard.keepalive_resends == settled
    v.offboard.send(moving)  # the caller is back: streaming, and keepalive armed again
    time.sleep(0.15)
    assert v.offboard.keepalive_resends > settled
    v.offboard.deactivate()
    time.sleep(0.05)
    stopped = v.offboard.keepalive_resends
    time.sleep(0.15)
    assert v.offboard.keepalive_resends == stopped


def test_a_disconnect_inside_a_send_does_not_wait_forever_for_the_ping_thread() -> None:
    """cflib's UDP driver reports a dead link inside ``send_packet``, while the sender holds
    the send lock; cflib's disconnect then joined the latency ping thread, which waits for
    that lock: a deadlock. The bounded stop returns, and the pinger ends once the lock is free.
    """
    cf = Crazyflie(rw_cache=None)
    bound_latency_stop(cf, timeout_s=0.2)
    cf._send_lock.acquire()  # the send that met the link error holds it
    try:
        cf.link_statistics.latency.start()  # its ping thread blocks on the send lock
        pinger = cf.link_statistics.latency._ping_thread_instance
        time.sleep(0.05)
        t0 = time.monotonic()
        cf.disconnected.call("udp://127.0.0.1:1")  # what cflib's link-error callback does
        assert time.monotonic() - t0 < 1.0
    finally:
        cf._send_lock.release()
    pinger.join(2.0)
    assert not pinger.is_alive()
    assert isinstance(cf.link_statistics.latency._stop_event, threading.Event)


def test_a_lost_hold_go_to_is_resent_until_the_supervisor_confirms_it() -> None:
    v = _connected({"bcMultiranger": 1})
    v.cf.high_level_commander = MagicMock(spec=HighLevelCommander)
    v.store.set_pose(Pose(1.0, 2.0, 0.8, 0.1))
    v.supervisor_bits = 0b11001  # armed, can fly, flying; HL not (yet) active
    calls = v.cf.high_level_commander.go_to

    def arrives_on_the_third_copy(*_args: object, **_kw: object) -> None:
        if calls.call_count == 3:
            v.supervisor_bits = (v.supervisor_bits or 0) | (1 << 8)  # HL control active

    calls.side_effect = arrives_on_the_third_copy
    t0 = time.monotonic()
    v.action.hold(timeout_s=3.0)  # the link clock's rate is 1: a copy every 0.5 s
    assert calls.call_count == 3
    assert 0.9 < time.monotonic() - t0 < 1.5
    assert calls.call_args.args[:3] == (1.0, 2.0, 0.8)


def test_a_command_waits_its_timeout_in_vehicle_time() -> None:
    v = _connected({"bcMultiranger": 1})
    v.cf.high_level_commander = MagicMock(spec=HighLevelCommander)
    v.store.set_pose(Pose(0.0, 0.0, 1.0, 0.0))
    v.supervisor_bits = 0b11001
    v._clock._rate = 10.0  # a SITL at 10x real time
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout, match=r"hold\(\): not confirmed .* within 3\.0 s"):
        v.action.hold(timeout_s=3.0)
    assert time.monotonic() - t0 < 0.6  # 3 vehicle s = 0.3 host s, not 3
    assert v.cf.high_level_commander.go_to.call_count >= 4  # resent every 0.05 host s


def test_a_lost_arming_request_is_resent() -> None:
    v = _connected({"bcMultiranger": 1})
    calls = v.cf.supervisor.send_arming_request

    def second_copy_answered(do_arm: bool) -> None:
        if calls.call_count == 2:  # the first was lost on the radio
            v._on_supervisor(MagicMock(data=bytes([0x81, 1, 1])))

    calls.side_effect = second_copy_answered
    v.action.arm(timeout_s=3.0)
    assert calls.call_count == 2
