"""Fault injection: a TOML file -> frozen ``FaultConfig`` (this module), and re-exports.

File format (every table and key optional; unknown keys are a ``ConfigError``)::

    [link]                      # defaults for every protocol link
    packet_loss_pct = 2.0       # each packet, each direction, lost with this probability (%)
    latency_s = 0.02            # added one-way latency, s
    jitter_s = 0.005            # standard deviation of extra latency, s
    down = [[30.0, 32.5]]       # windows [start_s, end_s) of vehicle time with the link dead
    retransmits = 3             # link-layer resends of a lost packet (the Crazyradio's ARC)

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

The per-subsystem configs live in ``sim_hil.fault_specs`` and the runtime models
(``LinkFaults``, ``WindField``) in ``sim_hil.fault_models``; both are re-exported here, so
``from sim_hil.faults import ...`` keeps working for every name.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from flightstack.core.errors import ConfigError
from sim_hil.fault_models import LinkFaults, WindField
from sim_hil.fault_specs import (
    BEAM_NAMES,
    BatteryFaultConfig,
    Gust,
    LinkFaultConfig,
    MocapFaultConfig,
    SensorFaultConfig,
    Vector3,
    WindConfig,
    Window,
    in_any_window,
)

_LINK_NAMES: Final[tuple[str, ...]] = ("mavlink", "crtp", "can")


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
        _count(r.num("retransmits", b.retransmits), "retransmits"),
    )
    r.finish()
    return cfg


def _count(value: float, name: str) -> int:
    if value != int(value):
        raise ConfigError(f"faults: {name} must be a whole number, got {value}")
    return int(value)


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


__all__ = [
    "BEAM_NAMES",
    "BatteryFaultConfig",
    "FaultConfig",
    "Gust",
    "LinkFaultConfig",
    "LinkFaults",
    "MocapFaultConfig",
    "SensorFaultConfig",
    "Vector3",
    "WindConfig",
    "WindField",
    "Window",
    "in_any_window",
]
