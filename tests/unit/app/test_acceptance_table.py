"""The acceptance table's pooled path figures over several runs (hand-made rows)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from tests.script_loader import load_script


def _table() -> Any:
    return load_script("acceptance_table", "acc_table")


def _row(seed: int, ratio: float | None, selector: str = "policy", **extra: Any) -> dict[str, Any]:
    return {"seed": seed, "link": "mavlink", "selector": selector, "path_ratio": ratio, **extra}


ENV0 = [100.0, 100.0, 120.0]  # median 100: 120 is 1.2x, out
ENV1 = [90.0, 91.0]


def _runs() -> list[list[dict[str, Any]]]:
    run_a = [
        _row(0, 1.0, env_paths_m=ENV0),
        _row(0, 1.21, env_paths_m=ENV0),  # the one failing row: run A is not whole
        _row(1, 0.9, env_paths_m=ENV1),
        _row(1, 0.9, env_paths_m=ENV1),
    ]
    run_b = [_row(0, 1.1), _row(0, 1.0), _row(1, 0.9), _row(1, 0.9)]
    return [run_a, run_b]


def test_pooled_splits_the_distance_into_per_world_offset_and_spread() -> None:
    table = _table()
    p = table.pooled(_runs())
    assert (p.selector, p.rows_within, p.rows, p.runs_whole, p.runs) == ("policy", 7, 8, 1, 2)
    seed0 = [0.0, math.log(1.21), math.log(1.1), 0.0]
    off0 = sum(seed0) / 4
    off1 = math.log(0.9)
    assert p.offset_max == pytest.approx((off0, 0))
    assert p.offset_min == pytest.approx((off1, 1))
    assert p.offset_rms == pytest.approx(math.sqrt((off0**2 + off1**2) / 2))
    # Seed 1's flights all sit at its offset: only seed 0's four rows spread.
    spread = math.sqrt(sum((x - off0) ** 2 for x in seed0) / 8)
    assert p.spread_rms == pytest.approx(spread)
    logs = seed0 + [off1] * 4
    assert p.rms_log_ratio == pytest.approx(math.sqrt(sum(x * x for x in logs) / 8))
    assert (p.env_within, p.env_draws) == (4, 5)
    text = table.format_pooled(p)
    assert "7/8 rows within 15%" in text
    assert "every row in 1/2 runs" in text


def test_pooled_refuses_mixed_selectors_and_runs_without_ratios() -> None:
    table = _table()
    with pytest.raises(ValueError, match="different selectors: nearest, policy"):
        table.pooled([[_row(0, 1.0)], [_row(0, 1.0, selector="nearest")]])
    with pytest.raises(ValueError, match="no row has a path ratio"):
        table.pooled([[_row(0, None)], [_row(1, None)]])


def test_main_pools_several_files_and_names_a_bad_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table = _table()
    row = {
        "landed": True, "termination_reason": "complete", "coverage": 0.99, "collisions": 0,
        "exploration_path_m": 100.0, "wall_time_s": 30.0, "decisions": 40,
        "latency_ms": {"total_ms": {"p99": 12.0}},
    }  # fmt: skip
    files = []
    for k, run in enumerate(_runs()):
        path = tmp_path / f"run{k}.json"
        path.write_text(json.dumps([{**row, **r} for r in run]))
        files.append(str(path))
    assert table.main(files) == 0
    out = capsys.readouterr().out
    assert out.count("rows pass;") == 2  # each run's own summary
    assert "policy, 2 runs: 7/8 rows" in out
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(SystemExit, match=r"bad\.json"):
        table.main([files[0], str(bad)])
