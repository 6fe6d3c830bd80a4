"""Sweep files, trial settings and the results table of ``training.sweep`` (no cluster)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from flightstack.core.errors import ConfigError

pytest.importorskip("ray.tune")

from training import callbacks as cb  # after the skip: these need ray.tune
from training.sweep import load_spec, main, result_rows, write_table
from training.sweep_trial import progress_metrics, train_config

pytestmark = pytest.mark.training
SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "shipped" / "weights_fp16.pt"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


def test_the_grid_is_the_cross_product_over_the_fixed_settings(tmp_path: Path) -> None:
    spec = load_spec(
        _write(
            tmp_path,
            f"""
name = "g"
cpus_per_trial = 2
[fixed]
total_steps = 1000
[grid]
seed = [0, 1, 2]
learning_rate = [3e-4, 1e-4]
init_from = ["", "{SHIPPED}"]
""",
        )
    )
    trials = spec.trials()
    assert len(trials) == 12
    assert {(t["seed"], t["learning_rate"], t["init_from"]) for t in trials} == {
        (s, lr, i) for s in (0, 1, 2) for lr in (3e-4, 1e-4) for i in ("", str(SHIPPED))
    }
    assert all(t["total_steps"] == 1000 and t["threads"] == 2 for t in trials)
    cfg = train_config(trials[1], tmp_path / "run", resume=False)
    assert cfg.ppo.learning_rate == 3e-4
    assert cfg.ppo.ent_coef == 0.01  # the default profile's, not set by the sweep
    assert cfg.init_from == SHIPPED
    assert cfg.total_steps == 1000
    assert not cfg.progress_bar
    # A resumed trial takes its weights from its checkpoint, not from init_from.
    resumed = train_config(trials[1], tmp_path / "run", resume=True)
    assert resumed.resume
    assert resumed.init_from is None


def test_the_example_sweep_loads(monkeypatch: pytest.MonkeyPatch) -> None:
    root = Path(__file__).resolve().parents[2]
    monkeypatch.chdir(root)  # its init_from is relative to the repository root
    spec = load_spec(root / "docs" / "sweep.toml")
    assert len(spec.trials()) == 32
    assert {t["init_from"] for t in spec.trials()} == {"", str(SHIPPED)}
    assert all(t["threads"] == 2 and t["n_envs"] == 2 for t in spec.trials())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grid]\nlearning_rat = [1e-4]\n", "learning_rat"),
        ("[fixed]\nout_dir = 'x'\n", "out_dir"),
        ("nme = 'x'\n", "nme"),
        ("[grid]\nseed = []\n", "no values"),
        ("[grid]\nent_coef = [-1.0]\n", "ent_coef"),
        ("[grid]\ninit_from = ['no/such.pt']\n", "no/such.pt"),
        ("[grid\n", "sweep.toml"),
    ],
)
def test_bad_sweep_files_are_named(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_spec(_write(tmp_path, text))


def test_the_command_refuses_a_bad_file_in_one_line(tmp_path: Path) -> None:
    lines: list[str] = []
    path = _write(tmp_path, "[grid]\nlr = [1]\n")
    assert main(["--config", str(path), "--out", str(tmp_path)], lines.append) == 2
    assert lines == [f"training.sweep: --config {path}: 'lr' is not a training setting"]


def test_metrics_come_from_the_run_directory(tmp_path: Path) -> None:
    assert progress_metrics(tmp_path, 64) == {"steps": 64, "restarts": 0}
    cb.write_json_atomic(tmp_path / cb.BEST_EVAL, {"mean_return": -1.5, "mean_path_m": 80.0,
                                                   "num_timesteps": 32})  # fmt: skip
    (tmp_path / "sweep_restarts.json").write_text(json.dumps([32]))
    assert progress_metrics(tmp_path, 64) == {
        "steps": 64, "restarts": 1, "best_return": -1.5, "best_path_m": 80.0, "best_at_steps": 32
    }  # fmt: skip


def _result(trial: str, seed: int, best: float | None, error: object = None) -> SimpleNamespace:
    metrics = {"trial_id": trial, "steps": 128, "restarts": 1 if seed else 0, "finished": True}
    if best is not None:
        metrics["best_return"] = best
    return SimpleNamespace(metrics=metrics, config={"seed": seed, "threads": 1},
                           error=error, path=f"/x/run_trial_{trial}")  # fmt: skip


def test_the_table_lists_every_trial_best_first(tmp_path: Path) -> None:
    results = [_result("a", 0, -2.0), _result("b", 1, -1.0), _result("c", 2, None, "lost")]
    rows = result_rows(results, ["seed"], tmp_path)
    assert [r["trial"] for r in rows] == ["b", "a", "c"]
    assert [r["status"] for r in rows] == ["done", "done", "error"]
    assert rows[0]["run_dir"] == str(tmp_path / "runs" / "b")
    csv_path, md_path = write_table(rows, tmp_path)
    with csv_path.open() as f:
        table = list(csv.DictReader(f))
    assert [(r["trial"], r["seed"], r["best_return"]) for r in table] == [
        ("b", "1", "-1.0"), ("a", "0", "-2.0"), ("c", "2", "")
    ]  # fmt: skip
    md = md_path.read_text().splitlines()
    assert md[0].startswith("| trial | seed | status | steps | restarts | best_return")
    assert len(md) == 5
    assert "run_dir" not in md[0]
