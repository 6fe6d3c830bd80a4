"""scripts/env_agreement.py: variants parsed, flights paired, agreement counted (hand-made rows)."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.script_loader import load_script


def _script() -> Any:
    return load_script("env_agreement")


def _row(seed: int, selector: str, path_m: float, link: str = "crazyflie") -> dict[str, Any]:
    return {
        "profile": "arena",
        "density": "low",
        "seed": seed,
        "selector": selector,
        "link": link,
        "exploration_path_m": path_m,
    }


def test_a_variant_is_a_name_and_typed_field_overrides() -> None:
    ea = _script()
    assert ea.parse_variant("base") == ("base", {})
    name, over = ea.parse_variant("beams:route_beams=4,route_turn_rad=1.74,path_measure=flown")
    assert name == "beams"
    assert over == {"route_beams": 4, "route_turn_rad": 1.74, "path_measure": "flown"}
    with pytest.raises(SystemExit, match="field=value"):
        ea.parse_variant("bad:route_beams")


def test_two_flights_of_one_world_are_paired_and_judged_by_15_percent() -> None:
    ea = _script()
    rows = [
        _row(1, "policy", 20.0),
        _row(1, "policy", 22.9, "mavlink"),  # 14.5 % apart: within
        _row(2, "policy", 20.0),
        _row(2, "policy", 23.1, "mavlink"),  # 15.5 %: not
        _row(3, "policy", 30.0),  # flown once: no pair
    ]
    assert ea.pair_agreement(rows) == (1, 2)


def test_figures_count_rows_within_15_percent_of_the_variants_env_path() -> None:
    ea = _script()
    rows = [_row(1, "nearest", 23.0), _row(2, "nearest", 20.0), _row(3, "nearest", 12.0)]
    env = {
        ("arena", "low", 1, "nearest"): (20.0, 18.0),  # 1.15: within (the bound counts)
        ("arena", "low", 2, "nearest"): (20.0, 20.0),  # 1.00
        ("arena", "low", 3, "nearest"): (20.0, 22.0),  # 0.60: not
    }
    text = ea.figures(rows, env)
    assert text.startswith("2/3 within")
    rms = math.sqrt((math.log(1.15) ** 2 + 0.0 + math.log(0.6) ** 2) / 3)
    assert f"rms {rms:.3f}" in text
    assert "mean 0.917" in text
    assert "env decisions 20.0" in text
