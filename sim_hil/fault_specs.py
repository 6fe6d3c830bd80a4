"""The per-subsystem fault descriptions: frozen, validated dataclasses (no parsing here).

``LinkFaultConfig`` (a protocol link: loss %, latency and jitter in s, down windows),
``SensorFaultConfig`` (a range sensor: dropout and spike %, dead windows, dead beams),
``MocapFaultConfig`` (frame loss windows and %, extra latency in s), ``WindConfig`` with its
``Gust`` list (ENU world frame, m/s) and ``BatteryFaultConfig`` (initial charge, extra
resistance in ohm, voltage sag windows in V). Each validates itself on construction and
raises ``ConfigError`` naming the bad field. ``sim_hil.faults`` parses the TOML file into
these and bundles them in ``FaultConfig``; all are re-exported there.

Times are on the vehicle clock (seconds since the emulator booted); a window is
[start_s, end_s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from flightstack.core.errors import ConfigError

Window = tuple[float, float]
Vector3 = tuple[float, float, float]
BEAM_NAMES: Final[tuple[str, ...]] = ("front", "back", "left", "right", "up")
"""The Multi-ranger's beams, in ``MultiRangerReading`` order (``dead_beams`` names)."""


def in_any_window(windows: tuple[Window, ...], t_s: float) -> bool:
    """True when ``t_s`` lies in one of the [start, end) windows."""
    return any(start <= t_s < end for start, end in windows)


def _check_windows(name: str, windows: tuple[Window, ...]) -> None:
    for w in windows:
        if len(w) != 2 or not (math.isfinite(w[0]) and math.isfinite(w[1]) and 0 <= w[0] < w[1]):
            raise ConfigError(
                f"{name}: window {w!r} must be [start_s, end_s] with 0 <= start < end"
            )


def _check_pct(name: str, value: float) -> None:
    if not 0.0 <= value <= 100.0:
        raise ConfigError(f"{name} must be a percentage in [0, 100], got {value}")


@dataclass(frozen=True)
class LinkFaultConfig:
    """Faults of one protocol link.

    Attributes:
        packet_loss_pct: Loss probability per packet and direction, %.
        latency_s: Added one-way latency, s.
        jitter_s: Standard deviation of the extra latency, s.
        down: Windows of vehicle time during which every packet is lost.
        retransmits: Link-layer resends of a lost packet before the loss reaches the
            protocol: ``packet_loss_pct`` is then the loss of one radio transmission (the
            Crazyradio's nRF24 auto-retransmit, which cflib sets to 3; 0 = every loss reaches
            the protocol, as on UDP).
    """

    packet_loss_pct: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    down: tuple[Window, ...] = ()
    retransmits: int = 0

    def __post_init__(self) -> None:
        """Validate."""
        _check_pct("packet_loss_pct", self.packet_loss_pct)
        if not (isinstance(self.retransmits, int) and 0 <= self.retransmits <= 15):
            raise ConfigError(f"retransmits must be an integer in [0, 15] (the nRF24's ARC), "
                              f"got {self.retransmits!r}")  # fmt: skip
        if not (0.0 <= self.latency_s <= 10.0 and 0.0 <= self.jitter_s <= 10.0):
            raise ConfigError("latency_s and jitter_s must be in [0, 10] s")
        _check_windows("down", self.down)


@dataclass(frozen=True)
class SensorFaultConfig:
    """Faults of a range sensor.

    Attributes:
        dropout_pct: Per-beam probability of reading out of range, %.
        spike_pct: Per-beam probability of reading a random range, %.
        dead_windows: Windows with no readings at all.
        dead_beams: Beams (``BEAM_NAMES``) that never read: a dead sensor of the deck.
    """

    dropout_pct: float = 0.0
    spike_pct: float = 0.0
    dead_windows: tuple[Window, ...] = ()
    dead_beams: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Validate."""
        _check_pct("dropout_pct", self.dropout_pct)
        _check_pct("spike_pct", self.spike_pct)
        _check_windows("dead", self.dead_windows)
        unknown = sorted(set(self.dead_beams) - set(BEAM_NAMES))
        if unknown:
            raise ConfigError(f"dead_beams: unknown beam(s) {unknown}; expected {BEAM_NAMES}")


@dataclass(frozen=True)
class MocapFaultConfig:
    """Faults of the motion-capture system.

    Attributes:
        loss_windows: Windows with every frame lost.
        dropout_pct: Extra long-run random frame loss, %.
        extra_latency_s: Added latency, s.
    """

    loss_windows: tuple[Window, ...] = ()
    dropout_pct: float = 0.0
    extra_latency_s: float = 0.0

    def __post_init__(self) -> None:
        """Validate."""
        _check_windows("mocap.loss", self.loss_windows)
        _check_pct("mocap.dropout_pct", self.dropout_pct)
        if self.dropout_pct >= 100.0:
            raise ConfigError("mocap.dropout_pct must be below 100")
        if not 0.0 <= self.extra_latency_s <= 1.0:
            raise ConfigError("mocap.extra_latency_s must be in [0, 1] s")


@dataclass(frozen=True)
class Gust:
    """A 1 - cos shaped gust.

    Attributes:
        start_s: Start, s.
        duration_s: Duration, s.
        velocity_m_s: Peak wind velocity added, ENU, m/s.
    """

    start_s: float
    duration_s: float
    velocity_m_s: Vector3

    def __post_init__(self) -> None:
        """Validate."""
        if not (self.start_s >= 0.0 and self.duration_s > 0.0):
            raise ConfigError("gust needs start_s >= 0 and duration_s > 0")
        if len(self.velocity_m_s) != 3 or not all(math.isfinite(v) for v in self.velocity_m_s):
            raise ConfigError("gust velocity_m_s must be 3 finite numbers")

    def at(self, t_s: float) -> float:
        """Shape factor 0..1 at ``t_s``."""
        tau = (t_s - self.start_s) / self.duration_s
        return 0.0 if not 0.0 <= tau <= 1.0 else 0.5 * (1.0 - math.cos(2.0 * math.pi * tau))


@dataclass(frozen=True)
class WindConfig:
    """Mean wind, turbulence and gusts.

    Attributes:
        mean_m_s: Mean wind, ENU, m/s.
        turbulence_sigma_m_s: Stationary standard deviation of the turbulence per axis, m/s.
        turbulence_time_constant_s: Correlation time of the turbulence, s.
        gusts: Discrete gusts.
    """

    mean_m_s: Vector3 = (0.0, 0.0, 0.0)
    turbulence_sigma_m_s: float = 0.0
    turbulence_time_constant_s: float = 2.0
    gusts: tuple[Gust, ...] = ()

    def __post_init__(self) -> None:
        """Validate."""
        if len(self.mean_m_s) != 3 or not all(math.isfinite(v) for v in self.mean_m_s):
            raise ConfigError("wind mean_m_s must be 3 finite numbers")
        if not (0.0 <= self.turbulence_sigma_m_s <= 20.0 and self.turbulence_time_constant_s > 0):
            raise ConfigError("wind turbulence needs sigma in [0, 20] and time constant > 0")


@dataclass(frozen=True)
class BatteryFaultConfig:
    """Battery faults.

    Attributes:
        initial_soc: Start charge instead of a full pack (None = the vehicle's).
        extra_resistance_ohm: Added series resistance (an aged pack), ohm.
        sag: (start_s, end_s, drop_v) windows of extra voltage drop.
    """

    initial_soc: float | None = None
    extra_resistance_ohm: float = 0.0
    sag: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        """Validate."""
        if self.initial_soc is not None and not 0.0 <= self.initial_soc <= 1.0:
            raise ConfigError(f"battery.initial_soc must be in [0, 1], got {self.initial_soc}")
        if not 0.0 <= self.extra_resistance_ohm <= 10.0:
            raise ConfigError("battery.extra_resistance_ohm must be in [0, 10]")
        _check_windows("battery.sag", tuple((s[0], s[1]) for s in self.sag))
        if any(not 0.0 <= s[2] <= 50.0 for s in self.sag):
            raise ConfigError("battery.sag drop_v must be in [0, 50]")

    def sag_v(self, t_s: float) -> float:
        """Extra voltage drop at ``t_s``, V."""
        return sum(d for s, e, d in self.sag if s <= t_s < e)
