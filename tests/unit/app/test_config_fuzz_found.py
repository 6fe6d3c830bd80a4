"""Flight files that crashed the loader (found by ``scripts/fuzz.py --decoder flight-toml``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.app.config import load_flight_config, mission_from_table
from flightstack.core.errors import ConfigError


@pytest.mark.parametrize("mission", ["mission = 3", 'mission = "arena"', "mission = [1, 2]"])
def test_a_mission_that_is_not_a_table_is_a_config_error(tmp_path: Path, mission: str) -> None:
    path = tmp_path / "flight.toml"
    path.write_text(f'{mission}\n[link]\nuri = "fake:"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[mission\] must be a table"):
        load_flight_config(path)


def test_mission_from_table_refuses_a_non_table() -> None:
    with pytest.raises(ConfigError, match="must be a table"):
        mission_from_table([("profile", "arena")])  # type: ignore[arg-type]
