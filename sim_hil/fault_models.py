"""The runtime fault models: what the servers and the simulator draw faults from.

``LinkFaults`` decides, per packet, whether a protocol link loses it (down windows on the
vehicle clock, random loss) and how much one-way latency it adds, s; the servers use it
through ``sim_hil.servers.common.FaultModel``. ``WindField`` gives the wind velocity over
time (ENU world frame, m/s): the mean, Ornstein-Uhlenbeck turbulence per axis and 1 - cos
gusts. Both are built from the configs in ``sim_hil.fault_specs`` and re-exported by
``sim_hil.faults``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sim_hil.fault_specs import LinkFaultConfig, Vector3, WindConfig, in_any_window


class LinkFaults:
    """Runtime fault model of one link, as the servers use it.

    Args:
        config: The link's faults.
        rng: Source of the latency jitter.
        clock: Returns the vehicle time, s (for the down windows); None = always time 0.
    """

    def __init__(
        self,
        config: LinkFaultConfig,
        rng: np.random.Generator,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.config = config
        self._rng = rng
        self._clock = clock
        self.dropped = 0

    @property
    def enabled(self) -> bool:
        """True when this link has any fault configured."""
        c = self.config
        return bool(c.packet_loss_pct or c.latency_s or c.jitter_s or c.down)

    def is_down(self, now_s: float) -> bool:
        """True inside a link-down window."""
        return in_any_window(self.config.down, now_s)

    def drop(self, rng: np.random.Generator) -> bool:
        """True when this packet is lost (down window, or random loss drawn from ``rng``)."""
        now = self._clock() if self._clock is not None else 0.0
        pct = self.config.packet_loss_pct
        # Lost only when the first transmission and every link-layer resend are.
        tries = 1 + self.config.retransmits
        lost = self.is_down(now) or (
            pct > 0.0 and all(rng.random() * 100.0 < pct for _ in range(tries))
        )
        self.dropped += int(lost)
        return lost

    def delay_s(self) -> float:
        """Extra one-way latency for this packet, s (never negative)."""
        c = self.config
        if c.jitter_s <= 0.0:
            return c.latency_s
        return max(c.latency_s + c.jitter_s * float(self._rng.standard_normal()), 0.0)


class WindField:
    """Wind velocity over time: mean + Ornstein-Uhlenbeck turbulence + gusts."""

    def __init__(self, config: WindConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._turb = [0.0, 0.0, 0.0]
        self._steady = config.turbulence_sigma_m_s == 0.0 and not config.gusts
        self._mean = config.mean_m_s

    def update(self, t_s: float, dt_s: float) -> Vector3:
        """Advance the turbulence by ``dt_s`` and return the wind at ``t_s``, ENU, m/s."""
        if self._steady:
            return self._mean  # the same object every time: callers may skip re-copying it
        cfg = self.config
        if cfg.turbulence_sigma_m_s > 0.0 and dt_s > 0.0:
            a = math.exp(-dt_s / cfg.turbulence_time_constant_s)
            k = cfg.turbulence_sigma_m_s * math.sqrt(1.0 - a * a)
            n = self._rng.standard_normal(3).tolist()
            self._turb = [a * self._turb[i] + k * float(n[i]) for i in range(3)]
        w = [cfg.mean_m_s[i] + self._turb[i] for i in range(3)]
        for g in cfg.gusts:
            f = g.at(t_s)
            if f > 0.0:
                w = [w[i] + f * g.velocity_m_s[i] for i in range(3)]
        return (w[0], w[1], w[2])
