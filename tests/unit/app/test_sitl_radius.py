"""The SITL planner inflation per airframe, and the acceptance script's path verdict."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest

from flightstack.app.sitl import AIRFRAME_RADIUS_M, CLEARANCE_M, planner_radius_m

ROOT = Path(__file__).resolve().parents[3]


def _acceptance() -> Any:
    spec = importlib.util.spec_from_file_location("acc", ROOT / "scripts" / "sitl_acceptance.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_planner_radius_is_body_plus_clearance_never_below_the_profile() -> None:
    assert planner_radius_m("default", "generic") == pytest.approx(
        AIRFRAME_RADIUS_M["generic"] + CLEARANCE_M
    )
    assert planner_radius_m("default", "crazyflie") == pytest.approx(0.30)
    # the profile's own radius is a floor: default plans with 0.2 m, paper with none
    assert planner_radius_m("paper", "crazyflie") == pytest.approx(0.30)
    assert planner_radius_m("default", "generic") > planner_radius_m("default", "crazyflie")
    # the arena flies slower: a Crazyflie plans with the profile's own 0.25 m, as its env
    assert planner_radius_m("arena", "crazyflie") == pytest.approx(0.25)
    assert planner_radius_m("arena", "generic") == pytest.approx(0.50)


def test_acceptance_verdict_uses_the_chosen_ratio() -> None:
    acc = _acceptance()
    row = {"landed": True, "termination_reason": "complete", "coverage": 0.99,
           "collisions": 0, "wall_time_s": 50.0, "path_ratio": 1.16}  # fmt: skip
    assert acc.verdict(row) == ["path 1.16x env"]
    row["path_ratio"] = 1.15
    assert acc.verdict(row) == []
    row["path_ratio"] = 0.84
    assert acc.verdict(row) == ["path 0.84x env"]
    row.update(path_ratio=None, collisions=1, coverage=0.9)
    assert acc.verdict(row) == ["coverage 90.0%", "collisions 1"]


def test_env_reference_is_the_median_over_noise_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    acc = _acceptance()
    calls: list[tuple[int, float | None, int]] = []
    paths = {0: 118.8, 1: 126.9, 2: 126.7, 3: None, 4: 140.0}

    def fake(
        seed: int, selector: str, model: Any, radius: float | None, draw: int, *world: str
    ) -> Any:
        calls.append((seed, radius, draw))
        assert world == ("default", "medium")
        return paths[draw]

    monkeypatch.setattr(acc, "env_path_m", fake)
    ref = acc.env_reference(3, "policy", None, 5, 0.55)
    assert calls == [(3, 0.55, k) for k in range(5)]
    assert ref["draw0"] == 118.8  # the seed's own stream is kept
    assert ref["median"] == pytest.approx((126.7 + 126.9) / 2)  # a failed episode is left out
    assert (ref["min"], ref["max"]) == (118.8, 140.0)
    one = acc.env_reference(3, "policy", None, 1)
    assert one["median"] == one["draw0"] == 118.8
    monkeypatch.setattr(acc, "env_path_m", lambda *a: None)
    assert acc.env_reference(3, "policy", None, 2)["median"] is None


def test_env_cache_reuses_episodes_and_misses_on_other_code_or_model(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    acc = _acceptance()
    calls: list[int] = []

    def fake(
        seed: int, selector: str, model: Any, radius: float | None, draw: int, *world: str
    ) -> Any:
        calls.append(draw)
        return 100.0 + draw

    monkeypatch.setattr(acc, "env_path_m", fake)
    file = tmp_path / "cache.json"
    model = tmp_path / "m.onnx"
    model.write_bytes(b"weights")
    first = acc.env_reference(3, "policy", model, 3, 0.55, acc.EnvCache(file, "abc", model))
    assert calls == [0, 1, 2]
    again = acc.EnvCache(file, "abc", model)  # a later run, same code and model
    assert acc.env_reference(3, "policy", model, 3, 0.55, again) == first
    assert calls == [0, 1, 2]
    assert again.hits == 3
    acc.env_reference(3, "policy", model, 3, 0.3, again)  # another planner radius
    assert calls == [0, 1, 2, 0, 1, 2]
    acc.env_reference(3, "policy", model, 3, 0.55, acc.EnvCache(file, "abd", model))
    assert len(calls) == 9  # other code
    model.write_bytes(b"retrained")
    acc.env_reference(3, "policy", model, 3, 0.55, acc.EnvCache(file, "abc", model))
    assert len(calls) == 12  # another model
    file.write_text("{not json")
    broken = acc.EnvCache(file, "abc", model)  # a damaged cache is ignored, not fatal
    assert acc.env_reference(3, "policy", model, 1, 0.55, broken)["median"] == 100.0


def test_env_code_digest_follows_the_env_sources(tmp_path: Path) -> None:
    acc = _acceptance()
    for folder in acc.ENV_SOURCES:
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "a.py").write_text("x = 1\n")
    (tmp_path / "flightstack" / "app").mkdir()
    before = acc.env_code_digest(tmp_path)
    (tmp_path / "flightstack" / "app" / "b.py").write_text("y = 2\n")
    assert acc.env_code_digest(tmp_path) == before  # the app layer is not the env's
    (tmp_path / "flightstack" / "mission" / "a.py").write_text("x = 3\n")
    assert acc.env_code_digest(tmp_path) != before  # the arena env stops at mission stand-offs
    (tmp_path / "training" / "a.py").write_text("x = 2\n")
    assert acc.env_code_digest(tmp_path) != before


def test_env_self_agreement_counts_each_seed_once_against_its_own_median() -> None:
    acc = _acceptance()
    seed0 = [100.0, 100.0, 100.0, 115.0, 116.0, 84.0, None]  # median 100: 116 and 84 are out
    seed1 = [50.0, 50.0, 57.0]  # median 50: 57 is 1.14x, in
    rows = [
        {"seed": 0, "link": "mavlink", "env_paths_m": seed0},
        {"seed": 0, "link": "crazyflie", "env_paths_m": seed0},  # same draws, not recounted
        {"seed": 1, "link": "mavlink", "env_paths_m": seed1},
        {"seed": 2, "link": "mavlink", "env_paths_m": []},  # no env path: nothing counted
    ]
    assert acc.env_self_agreement(rows) == (4 + 3, 6 + 3)
    assert acc.env_self_agreement([]) == (0, 0)


def _row(selector: str, ratio: float | None, flown: float, **extra: Any) -> dict[str, Any]:
    row = {"selector_requested": selector, "path_ratio": ratio, "exploration_path_m": flown,
           "env_path_m": flown / ratio if ratio else None, "landed": True,
           "termination_reason": "complete", "coverage": 0.97, "collisions": 0,
           "wall_time_s": 20.0, "decisions": 18}  # fmt: skip
    row.update(extra)
    return row


def test_the_path_criterion_is_stated_over_the_rows_of_a_run() -> None:
    acc = _acceptance()
    # 19 of 20 within 15 %, mean 1.02: holds
    rows = [_row("policy", 1.0, 20.0) for _ in range(18)]
    rows += [_row("policy", 1.14, 22.8), _row("policy", 1.26, 25.2)]
    fig = acc.path_criterion(rows)
    assert (fig["rows"], fig["within"]) == (20, 19)
    assert fig["mean_ratio"] == pytest.approx((18 + 1.14 + 1.26) / 20)
    assert fig["holds"]
    # two outside: 18/20 = 90 % < 95 %
    assert not acc.path_criterion([*rows[:-2], _row("policy", 1.2, 24), _row("policy", 0.8, 16)])[
        "holds"
    ]
    # every row within 15 % but the mean 1.10 is more than 5 % off 1
    assert not acc.path_criterion([_row("policy", 1.10, 22.0) for _ in range(10)])["holds"]
    # a row without a ratio counts as outside; no rows never hold
    assert acc.path_criterion([_row("policy", None, 0.0)])["holds"] is False
    assert acc.path_criterion([])["holds"] is False


def test_pooled_figures_per_selector_and_policy_over_nearest() -> None:
    acc = _acceptance()
    rows = [_row("policy", 1.0, 18.0), _row("policy", 1.0, 20.0)]
    rows += [_row("nearest", 1.0, 22.0), _row("nearest", 1.0, 24.0, coverage=0.9)]
    figures = acc.pooled(rows)
    assert list(figures) == ["policy", "nearest"]
    assert figures["policy"]["flown_mean_m"] == pytest.approx(19.0)
    assert figures["nearest"]["rows_pass"] == 1  # its 90 % coverage row fails on its own
    assert figures["nearest"]["coverage_min"] == pytest.approx(0.9)
    lines = acc.format_pooled(figures)
    assert lines[-1] == "policy / nearest: flown 0.826, env 0.826"
    assert "criterion holds" in lines[0]
