"""TOML fuzz targets: the fault file, the mission table and the flight config file.

Inputs are tables with some of the file's keys (from a schema: hand-written for the fault
file, read off the config dataclasses for the others), any values, written by a small TOML
writer, and sometimes edited into broken TOML or replaced by any text.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from fuzzing.harness import Reader, Target, fuzz_bytes, mutate


def _toml_key(key: str) -> str:
    return (
        key
        if key.replace("_", "").replace("-", "").isalnum() and key.isascii()
        else json.dumps(key)
    )


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def to_toml(table: dict[str, Any], prefix: str = "") -> str:
    """A small TOML writer: scalars first, then sub-tables and arrays of tables."""
    lines: list[str] = []
    subs: list[str] = []
    for key, value in table.items():
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        if isinstance(value, dict):
            subs.append(f"[{name}]\n" + to_toml(value, name))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            subs.extend(f"[[{name}]]\n" + to_toml(v, name) for v in value)
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    return "\n".join(lines) + "\n" + "".join(subs)


Schema = dict[str, Any]
"""Keys of a table -> None (a value) or a sub-schema (a table, or a list of one: an array of
tables)."""


def dataclass_schema(cls: type, depth: int = 0) -> Schema:
    """The keys of a config dataclass, nested dataclasses as sub-tables."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    out: Schema = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        kind = hints[f.name]
        nested = dataclasses.is_dataclass(kind) and isinstance(kind, type) and depth < 3
        out[f.name] = dataclass_schema(kind, depth + 1) if nested else None
    return out


def table(r: Reader, schema: Schema, depth: int = 0) -> dict[str, Any]:
    """A table with some of ``schema``'s keys (and now and then an unknown one), any values."""
    keys = [*schema, "bogus"]
    out: dict[str, Any] = {}
    for _ in range(r.u8() % 6):
        key = r.pick(keys)
        sub = schema.get(key)
        if isinstance(sub, dict) and r.u8() < 220 and depth < 4:
            out[key] = table(r, sub, depth + 1)
        elif isinstance(sub, list) and r.u8() < 220:
            out[key] = [table(r, sub[0], depth + 1) for _ in range(r.u8() % 3)]
        else:
            out[key] = r.value()
    return out


def toml_text(r: Reader, schema: Schema, base: dict[str, Any] | None = None) -> str:
    """TOML of a generated table, sometimes edited into broken TOML, sometimes any text."""
    mode = r.u8() % 8
    if mode == 0:
        return r.rest().decode("utf-8", errors="replace")
    text = to_toml({**(base or {}), **table(r, schema)})
    if mode == 1:
        text = mutate(text.encode(), r.edits(3)).decode("utf-8", errors="replace")
    return text


_LINK: Schema = {"packet_loss_pct": None, "latency_s": None, "jitter_s": None, "down": None}
_SENSOR: Schema = {"dropout_pct": None, "spike_pct": None, "dead": None}
FAULT_SCHEMA: Schema = {
    "link": _LINK,
    "mavlink": _LINK,
    "crtp": _LINK,
    "can": _LINK,
    "multiranger": _SENSOR,
    "lidar": _SENSOR,
    "mocap": {"loss": None, "dropout_pct": None, "extra_latency_s": None},
    "wind": {
        "mean_m_s": None,
        "turbulence_sigma_m_s": None,
        "turbulence_time_constant_s": None,
        "gusts": [{"start_s": None, "duration_s": None, "velocity_m_s": None}],
    },
    "battery": {
        "initial_soc": None,
        "extra_resistance_ohm": None,
        "sag": [{"start_s": None, "end_s": None, "drop_v": None}],
    },
}
"""The fault file's tables and keys (``sim_hil.faults``)."""


def _faults_run(_state: Any, data: bytes) -> None:
    from sim_hil.faults import FaultConfig

    FaultConfig.from_toml(toml_text(Reader(data), FAULT_SCHEMA))


def _mission_setup(_tmp: Path) -> Schema:
    from flightstack.mission.config import MissionConfig

    return {"profile": None, **dataclass_schema(MissionConfig)}


def _mission_run(schema: Schema, data: bytes) -> None:
    import tomllib

    from flightstack.app.config import mission_from_table

    r = Reader(data)
    text = toml_text(r, schema, {"profile": r.pick(["default", "arena", "paper", "nope"])})
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return  # the TOML parser's own refusal (the flight loader turns it into ConfigError)
    mission_from_table(table)


def _flight_setup(tmp: Path) -> Any:
    from flightstack.mission.config import MissionConfig

    schema: Schema = {
        "link": {"uri": None, "connect_timeout_s": None},
        "mocap": {"uri": None, "rate_hz": None},
        "mission": {"profile": None, **dataclass_schema(MissionConfig)},
        "log_dir": None,
    }
    return tmp, schema


def _flight_run(state: Any, data: bytes) -> None:
    from flightstack.app.config import load_flight_config

    tmp, schema = state
    path = tmp / "flight.toml"
    path.write_text(toml_text(Reader(data), schema), encoding="utf-8", errors="surrogatepass")
    load_flight_config(path)


def _path_state(tmp: Path) -> Path:
    return tmp


TARGETS: tuple[Target, ...] = (
    Target(
        "faults-toml",
        "sim_hil.faults.FaultConfig.from_toml",
        _path_state,
        fuzz_bytes(400),
        _faults_run,
    ),
    Target(
        "mission-toml",
        "flightstack.app.config.mission_from_table (MissionConfig.for_profile + overrides)",
        _mission_setup,
        fuzz_bytes(400),
        _mission_run,
    ),
    Target(
        "flight-toml",
        "flightstack.app.config.load_flight_config",
        _flight_setup,
        fuzz_bytes(400),
        _flight_run,
    ),
)
"""This family's targets, in ``--decoder all`` order: faults-toml, mission-toml, flight-toml."""
