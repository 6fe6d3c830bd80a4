"""Model selection on the validation worlds (``python -m training.validate``)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from training.seeds import VALIDATION, validation_seeds
from training.validate import density_of, main, make_tasks, paired, summarise

pytestmark = pytest.mark.training

SHIPPED = Path(__file__).resolve().parents[2] / "models" / "frontier_policy.onnx"


def test_tasks_are_world_major_and_inside_the_validation_range() -> None:
    tasks = make_tasks([Path("a.onnx"), Path("b.onnx")], 4, 2)
    assert [t.model_path for t in tasks[:2]] == ["a.onnx", "b.onnx"]
    assert [t.seed for t in tasks] == [s for s in range(900_000, 900_004) for _ in range(2)]
    assert all(t.seed in VALIDATION and t.method == "policy" for t in tasks)
    assert [density_of(t.seed) for t in tasks[::2]] == ["low", "medium", "high", "low"]
    assert {t.policy_views for t in tasks} == {2}


def test_paired_difference_and_its_standard_error() -> None:
    mean, se = paired([10.0, 20.0, 30.0], [11.0, 19.0, 33.0])
    assert mean == pytest.approx(1.0)
    assert se == pytest.approx(2.0 / math.sqrt(3))  # differences 1, -1, 3: sample std 2


def test_two_copies_of_a_model_read_the_same_paths(tmp_path: Path) -> None:
    copy = tmp_path / "copy.onnx"
    shutil.copyfile(SHIPPED, copy)
    out = tmp_path / "val.json"
    lines: list[str] = []
    argv = [str(SHIPPED), str(copy), "--worlds", "2", "--views", "1", "--no-progress"]
    assert main([*argv, "--out", str(out)], lines.append) == 0
    summary = json.loads(out.read_text())
    assert summary["seeds"] == [900_000, 900_001]
    assert summary["densities"] == ["low", "medium"]
    base, twin = summary["models"][str(SHIPPED)], summary["models"][str(copy)]
    assert base["path_m"] == twin["path_m"]
    assert all(p > 10.0 for p in base["path_m"])
    assert twin["paired_diff_to_first_m"] == 0.0
    assert len(lines) == 3


def test_bad_arguments_are_named(tmp_path: Path) -> None:
    lines: list[str] = []
    assert main([str(tmp_path / "none.onnx"), "--worlds", "1"], lines.append) == 1
    assert "none.onnx" in lines[-1]
    assert main([str(SHIPPED), str(SHIPPED), "--worlds", "1"], lines.append) == 1
    assert "twice" in lines[-1]
    assert main([str(SHIPPED), "--views", "3"], lines.append) == 1
    assert "--views" in lines[-1]
    assert main([str(SHIPPED), "--worlds", "0"], lines.append) == 1
    assert "validation seed count" in lines[-1]


def test_skip_leaves_out_the_first_validation_worlds() -> None:
    tasks = make_tasks([Path("a.onnx")], 3, 2, "arena", skip=30)
    assert [(t.seed, t.episode) for t in tasks] == [(900_030, 0), (900_031, 1), (900_032, 2)]
    assert validation_seeds(2, 30) == (900_030, 900_031)
    with pytest.raises(ConfigError, match="skip"):
        validation_seeds(2, -1)
    with pytest.raises(ConfigError, match="after skipping"):
        validation_seeds(len(VALIDATION), 1)


def test_baseline_episodes_follow_each_world_and_ratios_are_of_the_means(tmp_path: Path) -> None:
    tasks = make_tasks([Path("a.onnx")], 2, 2, "arena", baseline="nearest")
    assert [(t.method, t.seed) for t in tasks] == [
        ("policy", 900_000),
        ("nearest", 900_000),
        ("policy", 900_001),
        ("nearest", 900_001),
    ]
    assert {t.profile for t in tasks} == {"arena"}
    # By hand: model 9 and 12 m on a low and a medium world, the baseline 10 and 15 m.
    summary = summarise(
        [Path("a.onnx")], [900_000, 900_001], {"a.onnx": [9.0, 12.0]}, ("nearest", [10.0, 15.0])
    )
    row = summary["models"]["a.onnx"]
    assert summary["baseline"]["mean_path_m"] == pytest.approx(12.5)
    assert row["ratio_to_baseline"] == pytest.approx(10.5 / 12.5)
    assert row["ratio_to_baseline_by_density"] == pytest.approx({"low": 0.9, "medium": 0.8})


def test_a_baseline_run_reports_its_ratio(tmp_path: Path) -> None:
    out = tmp_path / "val.json"
    lines: list[str] = []
    argv = [
        str(SHIPPED),
        "--worlds",
        "1",
        "--views",
        "1",
        "--profile",
        "arena",
        "--baseline",
        "nearest",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv, lines.append) == 0
    summary = json.loads(out.read_text())
    base = summary["baseline"]["path_m"][0]
    model = summary["models"][str(SHIPPED)]["path_m"][0]
    assert base > 5.0
    assert model > 5.0
    assert summary["models"][str(SHIPPED)]["ratio_to_baseline"] == pytest.approx(model / base)
    assert lines[0].startswith("baseline nearest: mean")
    assert "x nearest" in lines[1]


def test_an_unknown_baseline_is_named() -> None:
    lines: list[str] = []
    assert main([str(SHIPPED), "--worlds", "1", "--baseline", "closest"], lines.append) == 1
    assert "--baseline" in lines[-1]
    assert "closest" in lines[-1]
