"""The project's Crazyflie onboard app, emulated: the link watchdog (``linkwd``).

Stock Crazyflie firmware levels out 500 ms after the last streamed setpoint and stops the
motors after 2 s (``COMMANDER_WDT_TIMEOUT_STABILIZE`` / ``_SHUTDOWN``): a radio link loss, or
a killed ground process, ends in a free fall. The app-layer program in
``firmware_bridge/crazyflie/onboard_app`` (C, built against the upstream firmware) replaces
that with the rules below, which this module reproduces on the emulated Crazyflie so that
SITL flies what a vehicle flashed with it would do. Its parameters exist only when the app is
flashed (``AutopilotConfig.onboard_apps``); ``linkwd.enable`` defaults to 0 (stock
behaviour) and the flight stack's bridge sets it to 1 on connecting.

Rules (vehicle time; checked at the control rate, the app every 20 ms):

1. Not enabled, or not flying: idle.
2. Idle, the streamed setpoints in charge and none for ``linkwd.holdMs`` (300 ms, before the
   firmware's 500 ms level-out): hand the commander to the high-level commander, as the
   firmware's notify-setpoint-stop does, and hover where the vehicle is (state: hovering).
3. Hovering for ``linkwd.landMs`` (9 s) without the stream coming back (a killed or hung
   ground process: cflib's thread may keep the link itself alive), or the radio link
   reported down (no packet from the ground for ``LINK_ACTIVITY_TIMEOUT_S``, radiolink's own
   rule) for that long: land on the high-level commander at ``linkwd.landVel`` (state:
   landing; a landing is not given up when the link returns).
4. Hovering, and streamed setpoints in charge again (they pre-empt the high-level commander):
   idle.

Frames: ENU world, metres, seconds.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Final

from sim_hil.autopilot_types import SEV_INFO, SEV_WARNING, LandedState
from sim_hil.params import ParamSpec, ParamType

if TYPE_CHECKING:
    from sim_hil.autopilot_loop import AutopilotLoop

LINK_WATCHDOG: Final[str] = "linkwd"
LINK_ACTIVITY_TIMEOUT_S: Final[float] = 1.0
"""The radio link counts as down this long after the last packet from the ground, s
(``RADIO_ACTIVITY_TIMEOUT_MS`` in the firmware's ``radiolink.c``)."""
HOVER_SEGMENT_S: Final[float] = 1.0
"""Duration of the high-level go-to that brakes the vehicle to a hover, s."""
MIN_LAND_S: Final[float] = 1.0


class LinkWatchdogState(enum.IntEnum):
    """The app's ``linkwd.state`` log variable."""

    IDLE = 0
    HOVERING = 1
    LANDING = 2


def link_watchdog_params() -> list[ParamSpec]:
    """The app's parameters (group ``linkwd``), as its C source declares them."""
    return [
        ParamSpec("linkwd.enable", ParamType.U8, 0, False, None, None,
                  "1: hover on a lost setpoint stream, land on a lost link (0: stock)"),
        ParamSpec("linkwd.holdMs", ParamType.U16, 300, False, None, None,
                  "streamed-setpoint silence before the app hovers, ms"),
        ParamSpec("linkwd.landMs", ParamType.U16, 9000, False, None, None,
                  "hover without the stream, or radio link down, this long: land, ms"),
        ParamSpec("linkwd.landVel", ParamType.FLOAT, 0.2, False, 0.05, 1.0,
                  "landing speed, m/s"),
    ]  # fmt: skip


class LinkWatchdog:
    """The app's state, stepped by the Crazyflie supervisor (``autopilot_rules``)."""

    def __init__(self) -> None:
        self.state = LinkWatchdogState.IDLE
        self._last_rx_s: float | None = None
        self._down_since_s: float | None = None
        self._hover_since_s = 0.0

    def packet_received(self, now_s: float) -> None:
        """A CRTP packet from the ground arrived (the radio link is alive)."""
        self._last_rx_s = now_s

    def step(self, ap: AutopilotLoop) -> None:
        """Apply rules 1-4 (see the module docstring) to the autopilot ``ap``."""
        from sim_hil.autopilot_rules import Priority

        now, p = ap._now_s, ap.params
        link_up = self._last_rx_s is not None and now - self._last_rx_s < LINK_ACTIVITY_TIMEOUT_S
        if link_up:
            self._down_since_s = None
        elif self._down_since_s is None:
            self._down_since_s = now
        flying = ap._armed and not ap._crashed and ap._landed is not LandedState.ON_GROUND
        if "linkwd.enable" not in p or not int(p.get("linkwd.enable")) or not flying:
            self.state = LinkWatchdogState.IDLE
            return
        streaming = ap._priority is Priority.STREAM and ap._stream_target is not None
        if self.state is LinkWatchdogState.HOVERING and streaming:
            self.state = LinkWatchdogState.IDLE
        silent_s = now - ap._watchdog_ref_s
        if (
            self.state is LinkWatchdogState.IDLE
            and streaming
            and silent_s > int(p.get("linkwd.holdMs")) / 1000.0
        ):
            e = ap._est
            ap._fly_segment((e.x, e.y, e.z), ap._target_yaw(), HOVER_SEGMENT_S)
            self.state = LinkWatchdogState.HOVERING
            self._hover_since_s = now
            ap._say(SEV_INFO, f"LINKWD: no setpoint for {silent_s * 1e3:.0f} ms, hovering")
        land_after_s = int(p.get("linkwd.landMs")) / 1000.0
        down = self._down_since_s
        link_down = down is not None and now - down > land_after_s
        hovering = self.state is LinkWatchdogState.HOVERING
        hovered = hovering and now - self._hover_since_s > land_after_s
        if self.state is not LinkWatchdogState.LANDING and (link_down or hovered):
            speed = max(p.get_float("linkwd.landVel"), 0.05)
            ap._hl_land(max(ap._est.z / speed, MIN_LAND_S))
            self.state = LinkWatchdogState.LANDING
            why = (
                f"link down for {now - down:.1f} s"
                if link_down and down is not None
                else (f"no setpoint for {now - self._hover_since_s:.1f} s")
            )
            ap._say(SEV_WARNING, f"LINKWD: {why}, landing")
