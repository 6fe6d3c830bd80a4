"""Actions, offboard setpoints and external pose of the Crazyflie bridge.

* Arming: deck and battery checks first (refused with the reason), then the supervisor's
  arming request (CRTP port 9, protocol >= 12), whose reply ``[0x81, success, is_armed]`` is
  awaited (and the request re-sent) for its timeout. Older firmware has no supervisor and
  arms itself.
* Take-off / land / hold: the high-level commander (take-off, land, go-to). It has no
  acknowledgement, so each call waits until the supervisor reports HL control active,
  re-sending the command every ``HL_RESEND_S`` of vehicle time (a packet lost on the radio is
  not resent by anyone else), for at most its timeout in vehicle time (at a SITL speed-up
  of 10, a 3 s wait in host time was 30 s of the vehicle's, the stack's failsafes blind).
* Offboard: ``send_position_setpoint`` (x, y, z, yaw in degrees) for position setpoints
  (``send_full_state_setpoint`` when they carry a velocity feed-forward) and
  ``send_hover_setpoint`` (body-frame velocity, yaw rate in deg/s, absolute height) for
  velocity ones, one per ``send()``; ``stop()`` sends notify-setpoint-stop so the high-level
  commander takes over again and holds.
* Mocap: extpose (position + quaternion, ENU / FLU) or extpos.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from firmware_bridge.crazyflie import codec
from flightstack.core.errors import CommandRejected, LinkTimeout
from flightstack.core.frames import quat_from_euler
from flightstack.core.types import Pose, Setpoint, SetpointKind
from flightstack.transport.errors import NotConnected
from flightstack.transport.timing import SetpointMeter
from flightstack.transport.vehicle import SetpointStats

if TYPE_CHECKING:
    from firmware_bridge.crazyflie.vehicle import CrazyflieVehicle


HL_RESEND_S = 0.5
"""High-level commands are re-sent this often while unconfirmed, vehicle s."""
MIN_WAIT_HOST_S = 0.2
"""A command's wait lasts at least this long in host time (a round trip at any speed-up), s."""


class CrazyflieActions:
    """Arm, disarm, take off, land, hold."""

    def __init__(self, vehicle: CrazyflieVehicle) -> None:
        self._v = vehicle

    def blockers(self) -> list[str]:
        """Why the Crazyflie cannot fly now, in words (empty: ready)."""
        v = self._v
        if v.lost_detail is not None:
            return [f"the link ({v.lost_detail})"]
        if not v.connected:
            return ["connect()"]
        missing = [self._deck_problem(name) for name in v.config.required_decks]
        out = [m for m in missing if m]
        battery = v.store.battery()
        if battery is None:
            out.append("battery telemetry (pm.vbat)")
        elif battery.voltage_v < v.config.min_arm_voltage_v:
            out.append(
                f"battery above {v.config.min_arm_voltage_v:.2f} V (now {battery.voltage_v:.2f} V)"
            )
        bits = v.supervisor_bits
        if bits is None:
            out.append("supervisor state")
        elif codec.has_bit(bits, codec.BIT_LOCKED) or codec.has_bit(bits, codec.BIT_CRASHED):
            out.append(f"supervisor unlocked (state: {codec.describe_bits(bits)}; reboot)")
        elif not codec.has_bit(bits, codec.BIT_CAN_ARM) and not codec.has_bit(
            bits, codec.BIT_ARMED
        ):
            out.append("supervisor 'can be armed' (position estimate / sensors not ready)")
        return out

    def _deck_problem(self, name: str) -> str:
        value = self._v.decks.get(name)
        if value is None:
            return f"deck.{name} (param missing: firmware without this deck driver)"
        if value != 1:
            return f"deck.{name} = {value}: deck not detected"
        return ""

    def _wait(
        self,
        done: Callable[[], bool],
        timeout_s: float,
        what: str,
        send: Callable[[], None] | None = None,
    ) -> None:
        """``send()`` now and every HL_RESEND_S until ``done()``, for ``timeout_s`` vehicle s."""
        if send is not None:
            send()
        rate = self._v.clock.rate
        rate = rate if math.isfinite(rate) and rate > 0.0 else 1.0
        start = time.monotonic()
        deadline = start + max(timeout_s / rate, MIN_WAIT_HOST_S)
        next_send = start + HL_RESEND_S / rate
        while not done():
            cf = self._v.require_link(what)
            now = time.monotonic()
            if now > deadline:
                raise LinkTimeout(
                    f"{what}: not confirmed by the supervisor within {timeout_s:.1f} s"
                )
            if send is not None and now >= next_send and cf is not None:
                send()
                next_send = now + HL_RESEND_S / rate
            time.sleep(0.01)

    def _await_reply(self, send: Callable[[], None], timeout_s: float, what: str) -> None:
        """Send the (idempotent) arming request until the supervisor replies."""
        self._v.arm_reply.clear()
        try:
            self._wait(self._v.arm_reply.is_set, timeout_s, what, send)
        except LinkTimeout as e:
            raise LinkTimeout(f"{what}: no supervisor reply within {timeout_s:.1f} s") from e

    def _bit(self, bit: int) -> bool:
        bits = self._v.supervisor_bits
        return bits is not None and codec.has_bit(bits, bit)

    def arm(self, timeout_s: float = 5.0) -> None:
        """Check decks and battery, then arm through the supervisor."""
        v = self._v
        cf = v.require_link("arm()")
        problems = [p for p in (self._deck_problem(n) for n in v.config.required_decks) if p]
        battery = v.store.battery()
        if battery is not None and battery.voltage_v < v.config.min_arm_voltage_v:
            problems.append(
                f"battery {battery.voltage_v:.2f} V < {v.config.min_arm_voltage_v:.2f} V"
            )
        if problems:
            raise CommandRejected("arm()", "; ".join(problems))
        if v.protocol_version < 12:
            return  # no supervisor port: legacy firmware arms on the first setpoint
        self._await_reply(lambda: cf.supervisor.send_arming_request(True), timeout_s, "arm()")
        success, armed = v.arm_result
        if not (success and armed):
            bits = codec.describe_bits(v.supervisor_bits or 0)
            console = "; ".join(v.console_tail()[-3:])
            reason = f"supervisor refused arming (state: {bits})"
            raise CommandRejected("arm()", reason + (f"; console: {console}" if console else ""))

    def disarm(self, timeout_s: float = 5.0, force: bool = False) -> None:
        """Disarm through the supervisor (refused while flying unless ``force``)."""
        v = self._v
        cf = v.require_link("disarm()")
        if self._bit(codec.BIT_FLYING) and not force:
            raise CommandRejected("disarm()", "vehicle is flying (use force=True to drop it)")
        v.offboard.deactivate()
        if v.protocol_version < 12:
            cf.commander.send_stop_setpoint()
            return
        self._await_reply(lambda: cf.supervisor.send_arming_request(False), timeout_s, "disarm()")
        if v.arm_result[1]:
            raise CommandRejected("disarm()", "supervisor still reports armed")

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> None:
        """High-level take-off to ``height_m`` at ``takeoff_speed_m_s``."""
        v = self._v
        label = f"takeoff({height_m:.2f})"
        cf = v.require_link(label)
        if v.protocol_version >= 12 and not self._bit(codec.BIT_ARMED):
            raise CommandRejected(label, "not armed")
        pose = v.store.pose()
        climb = height_m - (pose.z if pose is not None else 0.0)
        duration = max(1.0, climb / v.config.takeoff_speed_m_s)
        v.offboard.deactivate()
        self._wait(
            lambda: self._bit(codec.BIT_HL_ACTIVE) or self._bit(codec.BIT_FLYING),
            timeout_s,
            label,
            lambda: cf.high_level_commander.takeoff(height_m, duration, yaw=None),
        )

    def land(self, timeout_s: float = 5.0) -> None:
        """Hand control to the high-level commander and land at ``land_speed_m_s``."""
        v = self._v
        cf = v.require_link("land()")
        v.offboard.release(cf)
        pose = v.store.pose()
        duration = max(1.0, (pose.z if pose is not None else 1.0) / v.config.land_speed_m_s)
        self._wait(
            lambda: self._bit(codec.BIT_HL_ACTIVE) or not self._bit(codec.BIT_FLYING),
            timeout_s,
            "land()",
            lambda: cf.high_level_commander.land(0.0, duration, yaw=None),
        )

    def hold(self, timeout_s: float = 5.0) -> None:
        """Hold the current pose with a short high-level go-to."""
        v = self._v
        cf = v.require_link("hold()")
        pose = v.store.pose()
        if pose is None:
            raise CommandRejected("hold()", "no pose telemetry")
        v.offboard.release(cf)
        self._wait(
            lambda: self._bit(codec.BIT_HL_ACTIVE),
            timeout_s,
            "hold()",
            lambda: cf.high_level_commander.go_to(
                pose.x, pose.y, pose.z, pose.yaw, v.config.hold_duration_s
            ),
        )


class CrazyflieOffboard:
    """Streamed low-level setpoints (one per ``send``), with a bounded keepalive.

    The firmware levels out after 500 ms without a setpoint and stops the motors after 2 s.
    A host hiccup (a GC pause, a descheduled process; at a SITL speed-up of 10 a 200 ms
    stall is 2 s of vehicle time) must not drop the vehicle, so a keepalive thread re-sends
    the last setpoint, brought to rest (no velocity, no yaw rate), once ``keepalive_after_s``
    passes without one. It stops re-sending ``keepalive_max_s`` after the caller's last real
    setpoint: a flight stack that has hung still meets the firmware's watchdog.
    """

    def __init__(self, vehicle: CrazyflieVehicle) -> None:
        self._v = vehicle
        self._meter = SetpointMeter()
        self._active = False
        self._lock = threading.Lock()
        self._last: Setpoint | None = None
        self._last_real_s = 0.0
        self._last_tx_s = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.keepalive_resends = 0

    @property
    def is_active(self) -> bool:
        """True between ``start()`` and ``stop()``."""
        return self._active

    def stats(self) -> SetpointStats:
        """What the stream has sent."""
        return self._meter.stats()

    def deactivate(self) -> None:
        """Forget the stream (the caller hands control elsewhere)."""
        self._set_inactive()

    def release(self, cf: object) -> None:
        """Stop streaming and tell the firmware so, so the high-level commander may take over."""
        if self._active:
            self._set_inactive()
            cf.commander.send_notify_setpoint_stop()  # type: ignore[attr-defined]

    def start(self, setpoint: Setpoint, timeout_s: float = 5.0) -> None:
        """Start streaming with ``setpoint`` (the first low-level setpoint preempts HL)."""
        v = self._v
        v.require_link("offboard.start()")
        if v.protocol_version >= 12 and not codec.has_bit(v.supervisor_bits or 0, codec.BIT_ARMED):
            raise CommandRejected("offboard.start()", "not armed")
        self._meter.reset()
        self._active = True
        self.send(setpoint)
        old = self._thread
        if old is not None and old is not threading.current_thread():
            old.join(timeout=0.5)  # it exits within one poll period of the stop event
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._keepalive, name="crazyflie-keepalive", daemon=True
        )
        self._thread.start()

    def send(self, setpoint: Setpoint) -> None:
        """Send one setpoint now.

        Raises:
            NotConnected: Not started.
            LinkLost: The link is down.
            CommandRejected: The supervisor reports the vehicle crashed or locked.
        """
        v = self._v
        if not self._active:
            raise NotConnected("offboard.send() before offboard.start() (or after stop())")
        cf = v.require_link("offboard.send()")
        bits = v.supervisor_bits or 0
        if codec.has_bit(bits, codec.BIT_CRASHED) or codec.has_bit(bits, codec.BIT_LOCKED):
            self._set_inactive()
            raise CommandRejected("offboard.send()", f"supervisor: {codec.describe_bits(bits)}")
        with self._lock:
            self._transmit(cf, setpoint)
            now = v.clock.now_s()
            self._last, self._last_real_s, self._last_tx_s = setpoint, now, now
        self._meter.record(now)

    def _transmit(self, cf: Any, setpoint: Setpoint) -> None:
        """Encode one setpoint with the commander packet its kind needs."""
        if setpoint.kind is SetpointKind.VELOCITY:
            pose = self._v.store.pose()
            yaw = pose.yaw if pose is not None else 0.0
            c, s = math.cos(yaw), math.sin(yaw)
            vx_body, vy_body = c * setpoint.vx + s * setpoint.vy, -s * setpoint.vx + c * setpoint.vy
            # Protocol >= 9 (TYPE_HOVER): yaw rate counter-clockwise positive, deg/s.
            rate = math.degrees(setpoint.yaw_rate)
            cf.commander.send_hover_setpoint(vx_body, vy_body, rate, setpoint.z)
        elif setpoint.vx or setpoint.vy or setpoint.vz:
            # Full state carries the velocity feed-forward a moving setpoint needs.
            pos = (setpoint.x, setpoint.y, setpoint.z)
            vel = (setpoint.vx, setpoint.vy, setpoint.vz)
            quat = quat_from_euler(0.0, 0.0, setpoint.yaw)
            cf.commander.send_full_state_setpoint(pos, vel, (0.0, 0.0, 0.0), quat, 0.0, 0.0, 0.0)
        else:
            cf.commander.send_position_setpoint(
                setpoint.x, setpoint.y, setpoint.z, math.degrees(setpoint.yaw)
            )

    def _keepalive(self) -> None:
        """Keepalive thread (see the class docstring)."""
        cfg = self._v.config
        while not self._stop.wait(cfg.keepalive_poll_s):
            with self._lock:
                last = self._last
                if not self._active or last is None:
                    continue
                v = self._v
                now = v.clock.now_s()
                if now - self._last_real_s > cfg.keepalive_max_s:
                    continue
                if now - self._last_tx_s < cfg.keepalive_after_s:
                    continue
                cf = v.cf
                if cf is None or v.lost_detail is not None:
                    continue
                rest = dataclasses.replace(last, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0)
                try:
                    self._transmit(cf, rest)
                except Exception:  # noqa: BLE001 - a failed keepalive must not kill the thread
                    continue
                self._last_tx_s = now
                self.keepalive_resends += 1

    def _set_inactive(self) -> None:
        self._active = False
        self._stop.set()

    def stop(self) -> None:
        """Stop streaming; the high-level commander holds the current pose."""
        v = self._v
        if not self._active or v.cf is None or v.lost_detail is not None:
            self._set_inactive()
            return
        cf = v.cf
        self.release(cf)
        pose = v.store.pose()
        if pose is not None:
            cf.high_level_commander.go_to(
                pose.x, pose.y, pose.z, pose.yaw, v.config.hold_duration_s
            )


class CrazyflieMocap:
    """External pose input (extpose / extpos)."""

    def __init__(self, vehicle: CrazyflieVehicle) -> None:
        self._v = vehicle

    def send_external_pose(self, pose: Pose) -> None:
        """Forward one mocap pose (ENU world, FLU body) to the Crazyflie's estimator."""
        cf = self._v.require_link("send_external_pose()")
        if self._v.config.external_pose_orientation:
            qx, qy, qz, qw = quat_from_euler(pose.roll, pose.pitch, pose.yaw)
            cf.extpos.send_extpose(pose.x, pose.y, pose.z, qx, qy, qz, qw)
        else:
            cf.extpos.send_extpos(pose.x, pose.y, pose.z)
