"""LiPo battery model: open-circuit voltage curve, internal resistance, polarisation sag.

The pack supplies the electrical power the motors and avionics draw. Its terminal voltage is

    V = N * OCV(soc) - I * R_int - V_pol,     dV_pol/dt = (I * R_pol - V_pol) / tau_pol,

with the state of charge counted down by the current (coulomb counting) and the current found
from the power demand, ``P = I * V`` (the smaller root; beyond the pack's maximum power the
current saturates at ``V_oc / (2 R)``). The motors' maximum thrust scales with the square of
the terminal voltage (thrust ~ rotor speed^2 ~ voltage^2), so a sagging pack flies worse and
an empty one cannot hover. The OCV curve is a typical LiPo discharge curve (4.2 V full, 3.0 V
empty per cell).

A Crazyflie 2.1 (250 mAh 1S, about 7.5 W at hover) flies about 7 minutes before the firmware's
critical level (3.0 V); see ``BatteryConfig.crazyflie``.

``BatteryMonitor`` turns a measured quantity into the latched "ok"/"low"/"critical" level an
autopilot reports (a level must persist for ``persist_s`` and never goes back up in flight).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Final

from flightstack.core.errors import ConfigError

# Per-cell open-circuit voltage (V) against state of charge (0..1), a typical LiPo curve.
LIPO_OCV_CURVE: Final[tuple[tuple[float, float], ...]] = (
    (0.00, 3.00),
    (0.03, 3.30),
    (0.07, 3.50),
    (0.15, 3.64),
    (0.25, 3.70),
    (0.40, 3.77),
    (0.55, 3.83),
    (0.70, 3.92),
    (0.85, 4.04),
    (1.00, 4.20),
)
LEVEL_OK: Final[str] = "ok"
LEVEL_LOW: Final[str] = "low"
LEVEL_CRITICAL: Final[str] = "critical"
_LEVEL_RANK: Final[dict[str, int]] = {LEVEL_OK: 0, LEVEL_LOW: 1, LEVEL_CRITICAL: 2}


@dataclass(frozen=True)
class BatteryConfig:
    """A LiPo pack.

    Attributes:
        cells: Cells in series.
        capacity_ah: Usable capacity, Ah.
        internal_resistance_ohm: Pack ohmic resistance, ohm.
        polarization_resistance_ohm: Pack polarisation resistance (slow sag), ohm.
        polarization_time_constant_s: Time constant of the polarisation sag, s.
        initial_soc: State of charge at boot, 0..1.
        thrust_reference_cell_v: Cell voltage at which the motors give their rated maximum
            thrust, V (thrust scale = (V / (cells * this))^2).
        low_cell_v: Default low-battery threshold per cell (loaded, filtered), V.
        critical_cell_v: Default critical threshold per cell, V.
        ocv_curve: Per-cell (soc, volts) points, soc increasing from 0 to 1.
    """

    cells: int = 1
    capacity_ah: float = 0.25
    internal_resistance_ohm: float = 0.10
    polarization_resistance_ohm: float = 0.05
    polarization_time_constant_s: float = 15.0
    initial_soc: float = 1.0
    thrust_reference_cell_v: float = 3.9
    low_cell_v: float = 3.2
    critical_cell_v: float = 3.0
    ocv_curve: tuple[tuple[float, float], ...] = field(default=LIPO_OCV_CURVE)

    def __post_init__(self) -> None:
        """Validate; raise ``ConfigError`` naming the bad field."""
        if self.cells < 1:
            raise ConfigError(f"battery cells must be >= 1, got {self.cells}")
        for key in ("capacity_ah", "polarization_time_constant_s", "thrust_reference_cell_v"):
            if not getattr(self, key) > 0.0:
                raise ConfigError(f"battery {key} must be > 0, got {getattr(self, key)}")
        for key in ("internal_resistance_ohm", "polarization_resistance_ohm"):
            if not getattr(self, key) >= 0.0:
                raise ConfigError(f"battery {key} must be >= 0, got {getattr(self, key)}")
        if not 0.0 <= self.initial_soc <= 1.0:
            raise ConfigError(f"battery initial_soc must be in [0, 1], got {self.initial_soc}")
        if not self.critical_cell_v < self.low_cell_v:
            raise ConfigError("battery critical_cell_v must be below low_cell_v")
        socs = [p[0] for p in self.ocv_curve]
        volts = [p[1] for p in self.ocv_curve]
        if len(socs) < 2 or socs[0] != 0.0 or socs[-1] != 1.0 or socs != sorted(set(socs)):
            raise ConfigError("battery ocv_curve needs increasing soc points from 0 to 1")
        if volts != sorted(volts):
            raise ConfigError("battery ocv_curve voltages must not decrease with soc")

    @classmethod
    def crazyflie(cls) -> BatteryConfig:
        """The Crazyflie 2.1 stock pack: 250 mAh 1S LiPo."""
        return cls()

    @classmethod
    def generic_4s(cls) -> BatteryConfig:
        """A 5000 mAh 4S pack for a 1.5 kg quadrotor."""
        return cls(
            cells=4,
            capacity_ah=5.0,
            internal_resistance_ohm=0.06,
            polarization_resistance_ohm=0.03,
            polarization_time_constant_s=30.0,
            thrust_reference_cell_v=3.9,
            low_cell_v=3.5,
            critical_cell_v=3.3,
        )

    def ocv_cell_v(self, soc: float) -> float:
        """Open-circuit cell voltage at ``soc`` (clamped to 0..1), V."""
        s = min(max(soc, 0.0), 1.0)
        socs = [p[0] for p in self.ocv_curve]
        i = min(max(bisect.bisect_right(socs, s) - 1, 0), len(socs) - 2)
        (s0, v0), (s1, v1) = self.ocv_curve[i], self.ocv_curve[i + 1]
        return v0 + (v1 - v0) * (s - s0) / (s1 - s0)


class Battery:
    """The pack's state: charge, polarisation, terminal voltage and current."""

    def __init__(self, config: BatteryConfig | None = None) -> None:
        self.config = config if config is not None else BatteryConfig()
        self._soc = self.config.initial_soc
        self._v_pol = 0.0
        self._current_a = 0.0
        self._consumed_ah = 0.0
        self._extra_sag_v = 0.0
        self._extra_r_ohm = 0.0
        self._voltage_v = self.open_circuit_v
        self._thrust_scale = 1.0
        self._update_thrust_scale()

    @property
    def open_circuit_v(self) -> float:
        """Pack open-circuit voltage, V."""
        return self.config.cells * self.config.ocv_cell_v(self._soc)

    @property
    def voltage_v(self) -> float:
        """Terminal voltage under the present load, V."""
        return self._voltage_v

    @property
    def cell_voltage_v(self) -> float:
        """Terminal voltage per cell, V."""
        return self._voltage_v / self.config.cells

    @property
    def current_a(self) -> float:
        """Present discharge current, A."""
        return self._current_a

    @property
    def soc(self) -> float:
        """State of charge, 0..1."""
        return self._soc

    @property
    def remaining_pct(self) -> float:
        """Remaining charge, percent (0..100)."""
        return 100.0 * self._soc

    @property
    def consumed_mah(self) -> float:
        """Charge drawn since boot, mAh."""
        return 1000.0 * self._consumed_ah

    @property
    def thrust_scale(self) -> float:
        """Factor on the motors' rated maximum thrust at the present voltage (0..1.2)."""
        return self._thrust_scale

    def _update_thrust_scale(self) -> None:
        ref = self.config.cells * self.config.thrust_reference_cell_v
        self._thrust_scale = min(max(self._voltage_v / ref, 0.0) ** 2, 1.2)

    def set_faults(self, extra_sag_v: float = 0.0, extra_resistance_ohm: float = 0.0) -> None:
        """Injected sag: a voltage drop and extra series resistance (fault injection)."""
        self._extra_sag_v = max(extra_sag_v, 0.0)
        self._extra_r_ohm = max(extra_resistance_ohm, 0.0)

    def step(self, power_w: float, dt_s: float) -> None:
        """Draw ``power_w`` electrical watts for ``dt_s`` seconds.

        Args:
            power_w: Power demanded by motors and avionics, W (>= 0).
            dt_s: Time step, s (>= 0).
        """
        cfg = self.config
        r = cfg.internal_resistance_ohm + self._extra_r_ohm
        v_src = max(self.open_circuit_v - self._v_pol - self._extra_sag_v, 0.0)
        current = _current_for_power(max(power_w, 0.0), v_src, r)
        self._current_a = current
        self._voltage_v = max(v_src - current * r, 0.0)
        self._update_thrust_scale()
        alpha = 1.0 - math.exp(-dt_s / cfg.polarization_time_constant_s)
        self._v_pol += (current * cfg.polarization_resistance_ohm - self._v_pol) * alpha
        drawn_ah = current * dt_s / 3600.0
        self._consumed_ah += drawn_ah
        self._soc = max(self._soc - drawn_ah / cfg.capacity_ah, 0.0)


def _current_for_power(power_w: float, v_src: float, r_ohm: float) -> float:
    """Current that delivers ``power_w`` from a source ``v_src`` behind ``r_ohm`` (A)."""
    if power_w <= 0.0 or v_src <= 0.0:
        return 0.0
    if r_ohm <= 0.0:
        return power_w / v_src
    disc = v_src * v_src - 4.0 * r_ohm * power_w
    if disc <= 0.0:
        return v_src / (2.0 * r_ohm)  # maximum power transfer: the pack cannot give more
    return (v_src - math.sqrt(disc)) / (2.0 * r_ohm)


class BatteryMonitor:
    """Latched battery level from a measured quantity (voltage or remaining fraction).

    A lower level is entered after the quantity stays at or below its threshold for
    ``persist_s`` (filtering motor-load spikes, as the firmwares do); levels never go back up.
    """

    def __init__(self, persist_s: float = 2.0) -> None:
        if persist_s < 0.0:
            raise ConfigError(f"persist_s must be >= 0, got {persist_s}")
        self._persist_s = persist_s
        self._level = LEVEL_OK
        self._below_low_s = 0.0
        self._below_crit_s = 0.0

    @property
    def level(self) -> str:
        """``"ok"``, ``"low"`` or ``"critical"``."""
        return self._level

    def update(self, value: float, low: float, critical: float, dt_s: float) -> str:
        """Feed one measurement; return the (possibly lowered) level.

        Args:
            value: The measured quantity (V, or remaining fraction).
            low: Threshold of the low level (same unit).
            critical: Threshold of the critical level (same unit).
            dt_s: Time since the previous update, s.
        """
        self._below_low_s = self._below_low_s + dt_s if value <= low else 0.0
        self._below_crit_s = self._below_crit_s + dt_s if value <= critical else 0.0
        new = self._level
        if self._below_crit_s >= self._persist_s:
            new = LEVEL_CRITICAL
        elif self._below_low_s >= self._persist_s:
            new = LEVEL_LOW
        if _LEVEL_RANK[new] > _LEVEL_RANK[self._level]:
            self._level = new
        return self._level

    def reset(self) -> None:
        """Back to ``"ok"`` (a fresh pack)."""
        self._level = LEVEL_OK
        self._below_low_s = 0.0
        self._below_crit_s = 0.0
