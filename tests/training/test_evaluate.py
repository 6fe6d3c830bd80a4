"""The paired evaluator: seeds, statistics, files and their schema."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from flightstack.core.errors import ConfigError
from training.eval_stats import (
    CSV_COLUMNS,
    EpisodeRow,
    describe,
    paired,
    read_episodes_csv,
    summarise,
    summary_markdown,
    welch_p,
    write_episodes_csv,
)
from training.evaluate import episode_seed, main, make_tasks, run_local, run_ray

pytestmark = pytest.mark.training
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _row(method: str, k: int, length: float, density: str = "low") -> EpisodeRow:
    return EpisodeRow(
        method, density, k, episode_seed(0, density, k), 20, length, 30, 0, 0.99, True, False, 0.1
    )


def test_episode_seeds_depend_only_on_base_density_and_index() -> None:
    seeds = [episode_seed(0, "low", k) for k in range(1000)]
    assert seeds == [episode_seed(0, "low", k) for k in range(1000)]
    assert len(set(seeds)) == 1000
    assert all(0 <= s < 100_000 for s in seeds)
    assert episode_seed(0, "medium", 0) != episode_seed(0, "low", 0)
    assert episode_seed(1, "low", 0) != episode_seed(0, "low", 0)


def test_tasks_are_paired_across_methods() -> None:
    tasks = make_tasks(["nearest", "random"], ["low", "high"], 3, 5, "paper")
    by_key: dict[tuple[str, int], set[int]] = {}
    for t in tasks:
        by_key.setdefault((t.density, t.episode), set()).add(t.seed)
    assert len(tasks) == 12
    assert all(len(s) == 1 for s in by_key.values())
    assert {t.episode for t in tasks if t.record_trajectory} == {0}


def test_describe_uses_sample_std_and_a_t_interval() -> None:
    d = describe([1.0, 2.0, 3.0, 4.0])
    assert d["mean"] == 2.5
    assert d["n"] == 4
    assert d["std"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    half = stats.t.ppf(0.975, 3) * d["std"] / 2.0
    assert d["ci95"] == pytest.approx([2.5 - half, 2.5 + half])
    assert describe([7.0]) == {"mean": 7.0, "std": 0.0, "n": 1, "ci95": [7.0, 7.0]}


def test_welch_and_paired_tests_match_scipy() -> None:
    a, b = [10.0, 12.0, 11.0, 13.0], [14.0, 15.0, 13.5, 16.0]
    assert welch_p(a, b) == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    diff, p = paired(a, b)
    assert diff == pytest.approx(np.mean(np.subtract(a, b)))
    assert p == pytest.approx(stats.ttest_rel(a, b).pvalue)
    assert welch_p([1.0], b) is None


def test_summary_ratios_and_markdown() -> None:
    rows = [_row("nearest", k, 100.0 + k) for k in range(4)]
    rows += [_row("random", k, 300.0 + 2 * k) for k in range(4)]
    s = summarise(rows)
    assert set(s) == {"low"}
    assert s["low"]["random"]["ratio_to_nearest"] == pytest.approx(303.0 / 101.5)
    assert s["low"]["random"]["p_vs_nearest"] < 1e-4
    assert s["low"]["nearest"]["ratio_to_nearest"] == 1.0
    no_base = summarise([_row("random", k, 300.0 + k) for k in range(3)])
    assert no_base["low"]["random"]["ratio_to_nearest"] is None
    md = summary_markdown(s, {}, profile="paper")
    assert "128.33 ± 11.32" in md  # the paper's Nearest, low density
    with_ref = summary_markdown(summarise([*rows, _row("ig_ref", 0, 200.0)]), {}, profile="paper")
    assert "211.58 ± 25.47" in with_ref  # the reference-code variant sits beside IG's row
    assert "Random" in md
    assert "paper" not in summary_markdown(s, {}, profile="default").split("\n")[4]


def test_csv_round_trip(tmp_path: Path) -> None:
    rows = [_row("nearest", 1, 120.5), _row("random", 0, 300.25)]
    write_episodes_csv(tmp_path / "e.csv", rows)
    assert sorted(read_episodes_csv(tmp_path / "e.csv"), key=lambda r: r.method) == rows


def test_two_episode_evaluation_writes_every_file(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    lines: list[str] = []
    argv = [
        "--methods",
        "nearest,random,tare,omniscient,ig_ref",
        "--profile",
        "paper",
        "--densities",
        "low",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--workers",
        "1",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv, printer=lines.append) == 0
    assert "Nearest Frontier" in lines[0]
    assert "wall" in lines[-1]
    for name in ("episodes.csv", "summary.json", "summary.md", "curves.json", "trajectories.json"):
        assert (out / name).stat().st_size > 0
    for name in ("path_length_bars.png", "coverage_vs_distance.png", "trajectories.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    run = json.loads((out / "run.json").read_text())
    assert sorted(run["methods"]) == ["ig_ref", "nearest", "omniscient", "random", "tare"]
    assert (run["episodes"], run["seed"], run["profile"]) == (2, 3, "paper")
    assert run["policy_views"] is None  # no policy in this run
    with (out / "episodes.csv").open() as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == CSV_COLUMNS
        records = list(reader)
    assert len(records) == 10
    for k in ("0", "1"):
        assert len({r["seed"] for r in records if r["episode"] == k}) == 1  # paired
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"low"}
    assert set(summary["low"]) == {"nearest", "random", "tare", "omniscient", "ig_ref"}
    for entry in summary["low"].values():
        assert set(entry) == {"mean", "std", "n", "ci95", "ratio_to_nearest", "p_vs_nearest"}
        assert entry["n"] == 2
        assert len(entry["ci95"]) == 2
        assert entry["ci95"][0] <= entry["mean"] <= entry["ci95"][1]
        assert math.isfinite(entry["ratio_to_nearest"])
    traj = json.loads((out / "trajectories.json").read_text())
    assert set(traj["low"]["paths"]) == {"nearest", "random", "tare", "omniscient", "ig_ref"}


def test_process_pool_gives_the_same_episodes_as_in_process() -> None:
    tasks = make_tasks(["nearest", "random"], ["medium"], 1, 4, "paper")
    serial = run_local(tasks, 1, 600.0, progress=False)
    pooled = run_local(tasks, 2, 600.0, progress=False)
    # Same episodes, and in the order of the tasks whichever worker finished first.
    key = [(o.row.method, o.row.path_length_m, o.row.steps) for o in serial]
    assert key == [(o.row.method, o.row.path_length_m, o.row.steps) for o in pooled]
    assert [o.row.method for o in pooled] == [t.method for t in tasks]


def test_bad_command_lines_raise(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        main(["--methods", "greedy", "--out", str(tmp_path)])
    with pytest.raises(ConfigError):
        main(["--methods", "policy", "--out", str(tmp_path)])


def _rows_without_wall(path: Path) -> list[list[str]]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    drop = rows[0].index("wall_s")
    return [r[:drop] + r[drop + 1 :] for r in rows]


def test_the_ray_command_gives_the_process_pool_figures(tmp_path: Path) -> None:
    # As a user runs it: the module is __main__ in its own process, so the Ray workers must
    # find the task function elsewhere (the reported failure: "Can't get attribute '_env'
    # on <module '__main__'>"). The paired design makes both backends' figures identical.
    pytest.importorskip("ray")
    argv = ["--methods", "nearest,random", "--profile", "default", "--densities", "low"]
    argv += ["--episodes", "2", "--no-plots", "--no-progress"]
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "training.evaluate", *argv, "--ray", "local", "--out"]
    done = subprocess.run([*cmd, str(tmp_path / "ray")], cwd=root, env=env,
                          capture_output=True, text=True, timeout=150)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path / "pool")], lambda _: None) == 0
    ray_summary = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert ray_summary == json.loads((tmp_path / "pool" / "summary.json").read_text())
    assert set(ray_summary["low"]) == {"nearest", "random"}
    # Same rows in the same (task) order, whichever worker finished first.
    rows = _rows_without_wall(tmp_path / "ray" / "episodes.csv")
    assert rows == _rows_without_wall(tmp_path / "pool" / "episodes.csv")
    assert json.loads((tmp_path / "ray" / "run.json").read_text())["ray"] == "local"


def test_a_ray_task_must_be_importable_by_name() -> None:
    from training.cluster import check_task
    from training.eval_tasks import run_task

    check_task(run_task)
    with pytest.raises(ConfigError, match="module-level"):
        check_task(lambda t: t)

    def local(t: object) -> object:
        return t

    local.__module__ = "__main__"
    with pytest.raises(ConfigError, match="__main__"):
        check_task(local)


def test_a_ray_task_runs_with_sigint_unblocked() -> None:
    # Ray blocks SIGINT in its task thread, and children inherit the mask: the SITL emulator
    # then never saw the SIGINT that makes it write its ground truth.
    import signal
    import threading

    from training.cluster import run_unblocked

    def mask(_: object) -> set[int]:
        return set(signal.pthread_sigmask(signal.SIG_BLOCK, []))

    seen: dict[str, set[int]] = {}

    def like_ray() -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        seen["blocked"] = mask(None)
        seen["task"] = run_unblocked(mask, None)

    thread = threading.Thread(target=like_ray)
    thread.start()
    thread.join(timeout=10)
    assert signal.SIGINT in seen["blocked"]
    assert signal.SIGINT not in seen["task"]


def test_an_address_without_a_ray_head_is_refused_at_once() -> None:
    import socket

    from training.cluster import check_reachable

    with socket.socket() as s:  # a port that was just free: nobody listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConfigError, match="no Ray head listening"):
        check_reachable(f"127.0.0.1:{port}", timeout_s=2.0)
    with pytest.raises(ConfigError, match="HOST:PORT"):
        check_reachable("headnode")
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        check_reachable(f"127.0.0.1:{server.getsockname()[1]}")


def test_ray_missing_gives_a_clear_error() -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match="ray"):
            run_ray([], "local", 1.0)
    else:
        pytest.skip("ray is installed")


def test_a_policy_run_records_its_model_and_view_count(tmp_path: Path) -> None:
    model = Path(__file__).resolve().parents[2] / "models" / "frontier_policy.onnx"
    out = tmp_path / "eval"
    argv = ["--methods", "nearest,policy", "--model", str(model), "--policy-views", "1"]
    argv += ["--densities", "low", "--episodes", "1", "--workers", "1", "--no-plots"]
    assert main([*argv, "--out", str(out), "--no-progress"], printer=lambda _: None) == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["model"], run["policy_views"]) == (str(model), 1)
    assert json.loads((out / "summary.json").read_text())["low"]["policy"]["n"] == 1


def test_the_policy_defers_detours_except_in_the_paper_profile(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import training.eval_tasks as ev
    from flightstack.exploration.selectors import DetourRule
    from flightstack.policy.registry import make_selector

    seen: list[object] = []

    def fake(name: str, **kw: object) -> object:
        seen.append(kw.get("detour", "absent"))
        return make_selector("nearest")

    monkeypatch.setattr(ev, "make_selector", fake)
    for profile in ("default", "paper"):
        task = ev.EvalTask(method="policy", density="low", episode=0, seed=3, profile=profile,
                           max_steps=2, model_path="m.onnx")  # fmt: skip
        ev.run_episode(ev.FrontierSelectionEnv(profile=profile, max_steps=2), task)
    assert seen == [DetourRule(), None]
