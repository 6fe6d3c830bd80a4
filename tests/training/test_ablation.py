"""The ablation metrics (paper Table 4), the progress.csv loader and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.errors import ConfigError
from training.ablation import (
    LOSS_KEY,
    PATH_KEY,
    REWARD_KEY,
    STEP_KEY,
    VALUE_LOSS_KEY,
    Progress,
    compute_metrics,
    last_fraction_mask,
    load_progress,
    main,
    mean_abs_diff,
    minmax_normalise,
    residual_std,
    reward_peak,
    rolling_mean,
    std_last_fraction,
)

pytestmark = pytest.mark.training
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
HEADER = [STEP_KEY, "time/time_elapsed", REWARD_KEY, LOSS_KEY, VALUE_LOSS_KEY, PATH_KEY]


def arr(*values: float) -> np.ndarray:
    return np.array(values, dtype=np.float64)


def test_reward_peak_is_the_largest_finite_value() -> None:
    assert reward_peak(arr(-9.0, -4.2, math.nan, -5.1)) == -4.2
    assert math.isnan(reward_peak(arr(math.nan)))
    assert math.isnan(reward_peak(arr()))


def test_last_quarter_is_selected_by_timesteps_of_the_whole_run() -> None:
    steps = arr(0, 25, 50, 74, 75, 100)
    assert last_fraction_mask(steps, 100.0).tolist() == [False] * 4 + [True, True]
    # A series that stops early (e.g. no loss logged late) is judged against the run's end.
    assert not last_fraction_mask(arr(10, 20), 100.0).any()
    assert last_fraction_mask(steps, 100.0, fraction=1.0).all()
    with pytest.raises(ConfigError):
        last_fraction_mask(steps, 100.0, fraction=0.0)


def test_minmax_normalise_maps_onto_unit_interval() -> None:
    np.testing.assert_allclose(minmax_normalise(arr(-2.0, 0.0, 6.0)), [0.0, 0.25, 1.0])
    np.testing.assert_array_equal(minmax_normalise(arr(3.0, 3.0, 3.0)), [0.0, 0.0, 0.0])
    assert minmax_normalise(arr()).size == 0


def test_std_last_fraction_known_values() -> None:
    steps = arr(0, 25, 50, 75, 100)
    assert std_last_fraction(steps, arr(5, 5, 5, 5, 5), 100.0) == 0.0
    # Only the last two rows are in the last quarter: population std of (1, 3) is 1.
    assert std_last_fraction(steps, arr(-50, 40, 0, 1, 3), 100.0) == pytest.approx(1.0)
    assert math.isnan(std_last_fraction(arr(0, 10), arr(1, 2), 100.0))


def test_rolling_mean_windows() -> None:
    values = arr(1, 2, 3, 4)
    np.testing.assert_allclose(rolling_mean(values, 2), [math.nan, 1.5, 2.5, 3.5])
    np.testing.assert_allclose(rolling_mean(values, 3, min_periods=1), [1, 1.5, 2, 3])
    centred = rolling_mean(values, 3, min_periods=1, centred=True)
    np.testing.assert_allclose(centred, [1.5, 2, 3, 3.5])
    np.testing.assert_allclose(rolling_mean(values, 3, centred=True), [math.nan, 2, 3, math.nan])
    with pytest.raises(ConfigError):
        rolling_mean(values, 0)
    with pytest.raises(ConfigError):
        rolling_mean(values, 2, min_periods=3)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=30),
    st.integers(1, 12),
    st.booleans(),
)
def test_rolling_mean_matches_a_naive_loop(values: list[float], window: int, centred: bool) -> None:
    got = rolling_mean(np.array(values), window, min_periods=1, centred=centred)
    first = [i - (window // 2 if centred else window - 1) for i in range(len(values))]
    want = [np.mean(values[max(0, f) : f + window]) for f in first]
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_residual_std_known_values() -> None:
    # A straight line sits a constant distance above its trailing mean: no residual spread.
    assert residual_std(np.linspace(0.0, 1.0, 50)) == pytest.approx(0.0, abs=1e-12)
    assert residual_std(np.full(20, 0.3)) == pytest.approx(0.0, abs=1e-12)
    # 0, 1, 0, 1 ... 0 with w=2: the mean is 0.5 everywhere, 20 residuals of +-0.5 each.
    assert residual_std(np.append(np.tile(arr(0, 1), 10), 0.0), window=2) == pytest.approx(0.5)
    assert math.isnan(residual_std(np.zeros(9), window=10))


def test_mean_abs_diff_known_values() -> None:
    n = 11
    ramp = minmax_normalise(np.linspace(-7.0, 3.0, n))
    assert mean_abs_diff(ramp) == pytest.approx(1.0 / (n - 1))
    assert mean_abs_diff(np.tile(arr(0, 1), 5)) == pytest.approx(1.0)
    assert math.isnan(mean_abs_diff(arr(1.0)))


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.integers(-1000, 1000), min_size=2, max_size=40),  # spreads far above eps
    st.floats(0.1, 100.0),
    st.floats(-100.0, 100.0),
)
def test_normalised_metrics_ignore_scale_and_offset(
    values: list[int], scale: float, offset: float
) -> None:
    x = np.array(values, dtype=np.float64)
    y = x * scale + offset
    assert mean_abs_diff(minmax_normalise(y)) == pytest.approx(
        mean_abs_diff(minmax_normalise(x)), abs=1e-6
    )
    assert 0.0 <= minmax_normalise(y).min() <= minmax_normalise(y).max() <= 1.0


def _write_csv(path: Path, rows: list[list[str]], header: list[str] = HEADER) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(",".join(r) for r in [header, *rows]) + "\n"
    path.write_text(text, encoding="utf-8")


def test_loader_reads_empty_cells_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "progress.csv"
    _write_csv(
        path,
        [["1024", "8", "-13.5", "", "", ""], ["2048", "20", "-12.0", "0.5", "6.0", "140.25"]],
    )
    progress = load_progress(path)
    np.testing.assert_array_equal(progress.steps, [1024, 2048])
    assert math.isnan(progress.columns[LOSS_KEY][0])
    assert progress.columns[PATH_KEY][1] == 140.25
    steps, loss = progress.series(LOSS_KEY)
    assert steps.tolist() == [2048.0]
    assert loss.tolist() == [0.5]
    assert progress.series("eval/not_logged")[0].size == 0
    assert progress.up_to(1500).steps.tolist() == [1024.0]


def test_loader_tolerates_a_run_that_is_still_writing(tmp_path: Path) -> None:
    path = tmp_path / "progress.csv"
    _write_csv(path, [["1024", "8", "-13.5", "0.1", "1.0"]])  # a short row: padded with NaN
    path.write_text(path.read_text() + "2048,16,-1", encoding="utf-8")  # half-written line
    progress = load_progress(path)
    assert progress.steps.tolist() == [1024.0]
    assert math.isnan(progress.columns[PATH_KEY][0])


def test_loader_errors_name_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "progress.csv"
    with pytest.raises(ConfigError, match="nope"):
        load_progress(missing)
    path = tmp_path / "progress.csv"
    _write_csv(path, [["1024", "1"]], header=[STEP_KEY, REWARD_KEY])
    with pytest.raises(ConfigError, match=r"progress\.csv.*train/loss, train/value_loss"):
        load_progress(path)
    _write_csv(path, [["1024", "8", "-13.5", "x", "1", ""]])
    with pytest.raises(ConfigError, match="not a number"):
        load_progress(path)
    _write_csv(path, [["1", "2", "3", "4", "5", "6", "7"]])
    with pytest.raises(ConfigError, match="7 cells"):
        load_progress(path)


def test_compute_metrics_on_known_columns() -> None:
    steps = np.arange(1.0, 9.0) * 100.0  # 100 .. 800; last quarter: steps >= 600
    nan = math.nan
    progress = Progress(
        Path("p.csv"),
        {
            STEP_KEY: steps,
            "time/time_elapsed": steps / 10.0,
            REWARD_KEY: arr(-9, -8, -7, -6, -5, -4, -4, -4),
            LOSS_KEY: arr(nan, 8, 6, 4, 2, 0, 0, 0),
            VALUE_LOSS_KEY: arr(nan, 4, 3, 2, 1, 0, 1, 0),
            PATH_KEY: arr(nan, nan, nan, 150, nan, nan, 120, 130),
        },
    )
    m = compute_metrics(progress, window=3)
    assert m.reward_peak == -4.0
    assert m.reward_std_last == 0.0  # rows at 600, 700, 800
    assert m.train_loss_std_last == 0.0
    assert m.value_loss_std_last == pytest.approx(np.std([0.0, 0.25, 0.0]))
    assert m.train_loss_mean_abs_diff == pytest.approx(1.0 / 6.0)  # 0.25 x4, 0 x2
    # Normalised loss 1, .75, .5, .25, 0, 0, 0 minus its trailing mean (w=3, full windows).
    assert m.train_loss_residual_std == pytest.approx(np.std([-0.25, -0.25, -0.25, -1 / 12, 0]))
    assert m.steps == 800
    assert m.wall_s == 80.0
    assert (m.best_path_m, m.best_path_step, m.last_path_m) == (120.0, 700, 130.0)


def _make_run(root: Path, name: str, variant: str, n_rows: int, finished: bool) -> Path:
    run = root / name
    rng = np.random.default_rng(len(name))
    rows = []
    for i in range(1, n_rows + 1):
        loss = "" if i == 1 else f"{1.0 / i + 0.01 * rng.standard_normal():.5f}"
        path = f"{150.0 - i:.2f}" if i % 5 == 0 else ""
        rows.append([str(1024 * i), str(3 * i), f"{-14.0 + 0.2 * i:.4f}", loss, loss, path])
    _write_csv(run / "logs" / "progress.csv", rows)
    config = {"policy": {"variant": variant}, "train": {"seed": 0, "total_steps": 1024 * 50}}
    (run / "run_config.json").write_text(json.dumps(config), encoding="utf-8")
    if finished:
        summary = {"steps": 1024 * n_rows, "wall_s": 99.5, "steps_per_s": 10.0}
        (run / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return run


def test_cli_compares_two_runs_at_the_shorter_budget(tmp_path: Path) -> None:
    main_run = _make_run(tmp_path, "main", "attention", 40, finished=True)
    concat = _make_run(tmp_path, "concat", "concat", 22, finished=False)
    out = tmp_path / "ablation"
    printed: list[str] = []
    assert main([str(main_run), str(concat), "--out", str(out)], printer=printed.append) == 0
    table = (out / "ablation.md").read_text(encoding="utf-8")
    assert printed == [table]
    assert "| Metric | attention | concat | paper: No Attention | paper: Attention |" in table
    assert "-5.1341" in table
    assert "0.00089" in table
    assert "Budget: 22528 env steps (default" in table
    assert "running: 22528 of 51200 logged" in table
    doc = json.loads((out / "ablation.json").read_text(encoding="utf-8"))
    assert doc["budget"]["max_steps"] == 22528
    assert doc["budget"]["from_cli"] is False
    runs = {r["label"]: r for r in doc["runs"]}
    assert runs["attention"]["at_budget"]["steps"] == 22528
    assert runs["attention"]["whole_run"]["wall_s"] == 99.5
    assert runs["concat"]["whole_run"]["finished"] is False
    assert runs["attention"]["at_budget"]["best_path_m"] == pytest.approx(130.0)  # row 20
    assert runs["attention"]["at_budget"]["best_path_step"] == 20480
    assert doc["paper_table4"]["Attention"]["reward_peak"] == -4.2172
    assert (out / "ablation_curves.png").read_bytes()[:8] == PNG_MAGIC


def test_cli_max_steps_and_argument_checks(tmp_path: Path) -> None:
    a = _make_run(tmp_path, "a", "attention", 30, finished=True)
    b = _make_run(tmp_path, "b", "attention", 30, finished=True)
    out = tmp_path / "out"
    printed: list[str] = []
    main([str(a), str(b), "--out", str(out), "--max-steps", "10240"], printer=printed.append)
    assert "Budget: 10240 env steps (set by --max-steps)" in printed[0]
    assert "attention (a) | attention (b)" in printed[0]
    doc = json.loads((out / "ablation.json").read_text(encoding="utf-8"))
    assert doc["runs"][0]["at_budget"]["steps"] == 10240
    with pytest.raises(ConfigError, match="at least two"):
        main([str(a), "--out", str(out)], printer=printed.append)
    with pytest.raises(ConfigError, match="max-steps"):
        main([str(a), str(b), "--out", str(out), "--max-steps", "0"], printer=printed.append)
    with pytest.raises(ConfigError, match="run_config"):
        main([str(a), str(tmp_path / "missing"), "--out", str(out)], printer=printed.append)
