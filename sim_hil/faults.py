"""Fault injection: a TOML file -> frozen ``FaultConfig``, plus the runtime fault models.

File format (every table and key optional; unknown keys are a ``ConfigError``)::

    [link]                      # defaults for every protocol link
    packet_loss_pct = 2.0       # each packet, each direction, lost with this probability (%)
    latency_s = 0.02            # added one-way latency, s
    jitter_s = 0.005            # standard deviation of extra latency, s
    down = [[30.0, 32.5]]       # windows [start_s, end_s) of vehicle time with the link dead

    [mavlink]                   # per-protocol overrides, same keys as [link]
    [crtp]
    [can]

    [multiranger]               # also [lidar]
    dropout_pct = 1.0           # each beam reads out of range with this probability (%)
    spike_pct = 0.5             # each beam reads a random range with this probability (%)
    dead = [[12.0, 13.0]]       # windows with no readings at all
    dead_beams = ["front"]      # multiranger beams that never read (front/back/left/right/up)

    [mocap]
    loss = [[20.0, 22.0]]       # windows with every frame lost
    dropout_pct = 0.5           # extra random frame loss (%), bursty
    extra_latency_s = 0.0

    [wind]
    mean_m_s = [0.3, 0.0, 0.0]  # ENU
    turbulence_sigma_m_s = 0.1  # Ornstein-Uhlenbeck turbulence per axis
    turbulence_time_constant_s = 2.0
    [[wind.gusts]]
    start_s = 15.0
    duration_s = 2.0
    velocity_m_s = [1.5, 0.0, 0.0]   # peak, 1 - cos shaped

    [battery]
    initial_soc = 0.6
    extra_resistance_ohm = 0.05
    [[battery.sag]]
    start_s = 40.0
    end_s = 45.0
    drop_v = 0.3

Times are on the vehicle clock (seconds since the emulator booted).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from flightstack.core.errors import ConfigError

Window = tuple[float, float]
Vector3 = tuple[float, float, float]
_LINK_NAMES: Final[tuple[str, ...]] = ("mavlink", "crtp", "can")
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
    """

    packet_loss_pct: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    down: tuple[Window, ...] = ()

    def __post_init__(self) -> None:
        """Validate."""
        _check_pct("packet_loss_pct", self.packet_loss_pct)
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


@dataclass(frozen=True)
class FaultConfig:
    """Everything the emulator can break; the default breaks nothing.

    Attributes:
        links: Per-protocol link faults (``mavlink``, ``crtp``, ``can``).
        multiranger: Multi-ranger deck faults.
        lidar: Lidar faults.
        mocap: Mocap faults.
        wind: Wind and gusts.
        battery: Battery faults.
    """

    links: Mapping[str, LinkFaultConfig] = field(default_factory=dict)
    multiranger: SensorFaultConfig = field(default_factory=SensorFaultConfig)
    lidar: SensorFaultConfig = field(default_factory=SensorFaultConfig)
    mocap: MocapFaultConfig = field(default_factory=MocapFaultConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    battery: BatteryFaultConfig = field(default_factory=BatteryFaultConfig)

    def link(self, name: str) -> LinkFaultConfig:
        """The faults of link ``name`` (a perfect link when none are configured)."""
        if name not in _LINK_NAMES:
            raise ConfigError(f"unknown link {name!r}; expected one of {_LINK_NAMES}")
        return self.links.get(name, LinkFaultConfig())

    @classmethod
    def from_toml(cls, text: str) -> FaultConfig:
        """Parse TOML text (see the module docstring); ``ConfigError`` on any bad key/value."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"faults file is not valid TOML: {e}") from e
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | Path) -> FaultConfig:
        """Read a TOML file; ``ConfigError`` if unreadable or invalid."""
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigError(f"cannot read faults file {path}: {e}") from e
        return cls.from_toml(text)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FaultConfig:
        """Build from parsed TOML tables."""
        r = _Reader(data, "")
        base = r.table("link")
        base_cfg = _link(base) if base is not None else LinkFaultConfig()
        links = {}
        for name in _LINK_NAMES:
            sub = r.table(name)
            links[name] = _link(sub, base_cfg) if sub is not None else base_cfg
        mr, li, mo, wi, ba = (
            r.table(k) for k in ("multiranger", "lidar", "mocap", "wind", "battery")
        )
        r.finish()
        return cls(
            links=links,
            multiranger=_sensor(mr) if mr else SensorFaultConfig(),
            lidar=_sensor(li) if li else SensorFaultConfig(),
            mocap=_mocap(mo) if mo else MocapFaultConfig(),
            wind=_wind(wi) if wi else WindConfig(),
            battery=_battery(ba) if ba else BatteryFaultConfig(),
        )


class _Reader:
    """Typed access to one TOML table that remembers which keys were read."""

    def __init__(self, data: Mapping[str, Any], where: str) -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(f"faults: [{where}] must be a table")
        self._data, self._where, self._seen = data, where, set[str]()

    def _get(self, key: str) -> Any:
        self._seen.add(key)
        return self._data.get(key)

    def _name(self, key: str) -> str:
        return f"{self._where}.{key}" if self._where else key

    def table(self, key: str) -> _Reader | None:
        value = self._get(key)
        return None if value is None else _Reader(value, self._name(key))

    def tables(self, key: str) -> list[_Reader]:
        value = self._get(key)
        if value is None:
            return []
        if not isinstance(value, list):
            raise ConfigError(f"faults: {self._name(key)} must be an array of tables")
        return [_Reader(v, f"{self._name(key)}[{i}]") for i, v in enumerate(value)]

    def number(self, key: str, default: float | None) -> float | None:
        value = self._get(key)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"faults: {self._name(key)} must be a number, got {value!r}")
        return float(value)

    def num(self, key: str, default: float) -> float:
        value = self.number(key, default)
        return default if value is None else value

    def vector(self, key: str, default: Vector3) -> Vector3:
        value = self._get(key)
        if value is None:
            return default
        if not isinstance(value, list) or len(value) != 3:
            raise ConfigError(f"faults: {self._name(key)} must be [x, y, z], got {value!r}")
        x, y, z = (self._as_float(key, v) for v in value)
        return (x, y, z)

    def windows(self, key: str) -> tuple[Window, ...]:
        value = self._get(key)
        if value is None:
            return ()
        ok = isinstance(value, list) and all(isinstance(w, list) and len(w) == 2 for w in value)
        if not ok:
            raise ConfigError(f"faults: {self._name(key)} must be [[start_s, end_s], ...]")
        return tuple((self._as_float(key, w[0]), self._as_float(key, w[1])) for w in value)

    def names(self, key: str) -> tuple[str, ...]:
        value = self._get(key)
        if value is None:
            return ()
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"faults: {self._name(key)} must be a list of names, got {value!r}")
        return tuple(value)

    def _as_float(self, key: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"faults: {self._name(key)} holds a non-number {v!r}")
        return float(v)

    def finish(self) -> None:
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise ConfigError(f"faults: unknown key(s) {', '.join(self._name(k) for k in unknown)}")


def _link(r: _Reader, base: LinkFaultConfig | None = None) -> LinkFaultConfig:
    b = base or LinkFaultConfig()
    cfg = LinkFaultConfig(
        r.num("packet_loss_pct", b.packet_loss_pct),
        r.num("latency_s", b.latency_s),
        r.num("jitter_s", b.jitter_s),
        r.windows("down") or b.down,
    )
    r.finish()
    return cfg


def _sensor(r: _Reader) -> SensorFaultConfig:
    cfg = SensorFaultConfig(
        r.num("dropout_pct", 0.0), r.num("spike_pct", 0.0), r.windows("dead"), r.names("dead_beams")
    )
    r.finish()
    return cfg


def _mocap(r: _Reader) -> MocapFaultConfig:
    cfg = MocapFaultConfig(
        r.windows("loss"), r.num("dropout_pct", 0.0), r.num("extra_latency_s", 0.0)
    )
    r.finish()
    return cfg


def _wind(r: _Reader) -> WindConfig:
    gusts = []
    for g in r.tables("gusts"):
        gusts.append(
            Gust(
                g.num("start_s", 0.0),
                g.num("duration_s", 1.0),
                g.vector("velocity_m_s", (0.0, 0.0, 0.0)),
            )
        )
        g.finish()
    cfg = WindConfig(
        r.vector("mean_m_s", (0.0, 0.0, 0.0)),
        r.num("turbulence_sigma_m_s", 0.0),
        r.num("turbulence_time_constant_s", 2.0),
        tuple(gusts),
    )
    r.finish()
    return cfg


def _battery(r: _Reader) -> BatteryFaultConfig:
    sag = []
    for s in r.tables("sag"):
        sag.append((s.num("start_s", 0.0), s.num("end_s", 0.0), s.num("drop_v", 0.0)))
        s.finish()
    cfg = BatteryFaultConfig(
        r.number("initial_soc", None), r.num("extra_resistance_ohm", 0.0), tuple(sag)
    )
    r.finish()
    return cfg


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
        lost = self.is_down(now) or (
            self.config.packet_loss_pct > 0.0 and rng.random() * 100.0 < self.config.packet_loss_pct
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
