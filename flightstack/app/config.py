"""Configuration files: TOML -> frozen config dataclasses (the composition root's job).

A flight file (``flightstack fly --config flight.toml``) looks like::

    [link]
    uri = "crazyflie:radio://0/80/2M/E7E7E7E7E7"
    connect_timeout_s = 20.0   # give up connecting after this long
    # signing_key_file = "mavlink.key"  # MAVLink 2 signing (32 raw bytes or 64 hex digits)

    [mocap]
    uri = "motioncapture:optitrack:192.168.0.135:cf1"

    [mission]
    profile = "arena"          # the profile the core configs come from
    cruise_height_m = 1.0

    [mission.selection]
    selector = "policy"
    model_path = "models/frontier_policy.onnx"

    [mission.spin]
    yaw_rate_rad_s = 0.35
    stop_threshold_rad = 0.15

    [mission.controller.xy]
    kp = 1.0
    ki = 0.01

Every ``[mission.*]`` table maps onto the field of the same name of ``MissionConfig`` (and
nested tables onto nested config dataclasses); unknown keys and wrong types are refused
with a ``ConfigError`` naming the key. This module and the ``__main__`` modules are the only
places that read files, environment variables or argv.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from flightstack.core.errors import ConfigError
from flightstack.mission.config import MissionConfig

T = TypeVar("T")


@dataclass(frozen=True)
class FlightConfig:
    """A real-flight set-up.

    Attributes:
        link_uri: Vehicle link, e.g. ``crazyflie:radio://0/80/2M/E7E7E7E7E7``.
        connect_timeout_s: The link must be up within this long, s.
        signing_key_file: MAVLink 2 signing key file for a ``mavlink:`` link (None: unsigned).
        mocap_uri: Mocap source (``motioncapture:...``), "" when the vehicle has its own.
        mocap_rate_hz: Rate at which mocap poses are relayed to the vehicle, Hz.
        mission: The mission configuration.
        log_dir: Where run folders go.
    """

    link_uri: str = ""
    connect_timeout_s: float = 20.0
    signing_key_file: Path | None = None
    mocap_uri: str = ""
    mocap_rate_hz: float = 100.0
    mission: MissionConfig = field(default_factory=lambda: MissionConfig.for_profile("arena"))
    log_dir: Path = Path("runs")

    def __post_init__(self) -> None:
        """Validate."""
        if not (math.isfinite(self.mocap_rate_hz) and self.mocap_rate_hz > 0.0):
            raise ConfigError(f"mocap rate must be > 0, got {self.mocap_rate_hz}")
        if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s > 0.0):
            raise ConfigError(f"link connect timeout must be > 0 s, got {self.connect_timeout_s}")
        if self.signing_key_file is not None and not self.link_uri.startswith("mavlink:"):
            raise ConfigError("[link] signing_key_file needs a mavlink: link")

    def bridge_options(self) -> dict[str, object]:
        """Options for the link's bridge (``wiring.make_vehicle``)."""
        if self.signing_key_file is None:
            return {}
        return {"signing_key_file": self.signing_key_file}


def _convert(value: Any, kind: Any, where: str) -> Any:
    """Convert one TOML value to the annotated type ``kind`` (dataclass, Path, number...)."""
    origin = typing.get_origin(kind)
    if dataclasses.is_dataclass(kind) and isinstance(kind, type):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table")
        return build(kind, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(kind)
        if value is None and type(None) in args:
            return None  # TOML has no null, but a logged configuration (JSON) does
        options = [a for a in args if a is not type(None)]
        return _convert(value, options[0], where) if options else value
    if kind is Path:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a path string")
        return Path(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if kind in (int, str, bool) and not isinstance(value, kind):
        raise ConfigError(f"{where} must be a {kind.__name__}, got {value!r}")
    return value


def build(cls: type[T], table: dict[str, Any], where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a TOML table, defaults for missing keys.

    Raises:
        ConfigError: Unknown key, wrong type, or a value the dataclass refuses.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(table) - names
    if unknown:
        raise ConfigError(f"unknown key(s) {sorted(unknown)} in [{where or cls.__name__}]")
    kwargs = {k: _convert(v, hints[k], f"{where}.{k}" if where else k) for k, v in table.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ConfigError(f"[{where or cls.__name__}]: {e}") from e


def mission_from_table(table: dict[str, Any]) -> MissionConfig:
    """A ``MissionConfig`` from a ``[mission]`` table: its profile's defaults, then the table.

    Raises:
        ConfigError: Not a table, an unknown profile or key, or a bad value.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"[mission] must be a table, got {type(table).__name__}")
    data = dict(table)
    profile = data.pop("profile", "default")
    if not isinstance(profile, str):
        raise ConfigError("mission.profile must be a string")
    base = MissionConfig.for_profile(profile)
    hints = typing.get_type_hints(MissionConfig)
    overrides: dict[str, Any] = {}
    for key, value in data.items():
        if key not in hints:
            raise ConfigError(f"unknown key {key!r} in [mission]")
        current = getattr(base, key)
        if isinstance(value, dict) and dataclasses.is_dataclass(current):
            merged = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
            overrides[key] = build(type(current), _merge(_plain(merged), value), f"mission.{key}")
        else:
            overrides[key] = _convert(value, hints[key], f"mission.{key}")
    return dataclasses.replace(base, **overrides)


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``update`` applied, tables merged recursively (a key at a time)."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _plain(values: dict[str, Any]) -> dict[str, Any]:
    """Dataclass fields as TOML-like values (nested dataclasses as dicts) for re-building."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            out[k] = _plain({f.name: getattr(v, f.name) for f in dataclasses.fields(v)})
        elif isinstance(v, Path):
            out[k] = str(v)
        else:
            out[k] = v
    return out


def load_flight_config(path: Path) -> FlightConfig:
    """Read a flight TOML file.

    Raises:
        ConfigError: Unreadable file, bad TOML, unknown keys or bad values.
    """
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path} is not valid TOML: {e}") from e
    return flight_from_dict(data)


def flight_from_dict(data: dict[str, Any]) -> FlightConfig:
    """A ``FlightConfig`` from parsed TOML."""
    unknown = set(data) - {"link", "mocap", "mission", "log_dir"}
    if unknown:
        raise ConfigError(f"unknown table(s) {sorted(unknown)}")
    link = data.get("link", {})
    mocap = data.get("mocap", {})
    if not isinstance(link, dict) or not isinstance(mocap, dict):
        raise ConfigError("[link] and [mocap] must be tables")
    if set(link) - {"uri", "connect_timeout_s", "signing_key_file"} or set(mocap) - {
        "uri",
        "rate_hz",
    }:
        raise ConfigError(
            "[link] takes 'uri', 'connect_timeout_s' and 'signing_key_file'; "
            "[mocap] takes 'uri' and 'rate_hz'"
        )
    key = link.get("signing_key_file")
    mission = mission_from_table(data.get("mission", {"profile": "arena"}))
    return FlightConfig(
        link_uri=str(link.get("uri", "")),
        connect_timeout_s=_convert(
            link.get("connect_timeout_s", 20.0), float, "link.connect_timeout_s"
        ),
        signing_key_file=None if key is None else _convert(key, Path, "link.signing_key_file"),
        mocap_uri=str(mocap.get("uri", "")),
        mocap_rate_hz=_convert(mocap.get("rate_hz", 100.0), float, "mocap.rate_hz"),
        mission=mission,
        log_dir=Path(str(data.get("log_dir", "runs"))),
    )
