"""A real two-node Ray cluster on this machine: an evaluation, and a sweep losing a node.

``ray start --head`` and ``ray start --address`` (``training.local_cluster``: own free
ports, own temp dir, one CPU per node, stopped by PID at the end) run the evaluation command
and a two-trial tiny sweep. Once both trials run (one per node: each holds the node's only
CPU) and have reported a checkpoint, the worker node's raylet and everything under it are
killed; the sweep must still finish both trials, the lost one resumed from its checkpoint.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from training.evaluate import main as evaluate_main
from training.local_cluster import LocalCluster
from training.validate import main as validate_main

pytestmark = [pytest.mark.training, pytest.mark.timeout(900)]
ROOT = Path(__file__).resolve().parents[2]
TINY_SWEEP = """
name = "tiny"
max_failures = 2

[fixed]
env_kind = "toy"
toy_size = 36
total_steps = 1024
n_steps = 64
batch_size = 64
n_epochs = 1
checkpoint_every = 64
eval_every = 1024
eval_episodes = 1

[grid]
seed = [0, 1]
"""


@pytest.fixture
def two_nodes() -> Iterator[LocalCluster]:
    pytest.importorskip("ray.tune")
    temp = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))
    cluster = LocalCluster(temp, workers=1, cpus_per_node=1)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()
        assert cluster.pids() == [], "a process of the test's cluster outlived it"


def _wait_for(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


TOTAL_STEPS = 1024


def _reported_steps(exp_dir: Path) -> list[int]:
    """The last step count Tune's driver took in from each trial that has reported."""
    steps = []
    for log in exp_dir.glob("run_trial_*/result.json"):
        lines = log.read_text().strip().splitlines()
        if lines:
            steps.append(int(json.loads(lines[-1])["steps"]))
    return steps


def test_two_nodes_evaluate_and_a_sweep_survives_a_lost_node(
    two_nodes: LocalCluster, tmp_path: Path
) -> None:
    cluster = two_nodes
    address = cluster.address
    start = time.monotonic()
    # An evaluation and a validation on the cluster (one Ray job, connected here) give the
    # in-process figures. (The commands run as __main__: test_evaluate's subprocess test.)
    from training.cluster import connect

    argv = ["--methods", "nearest", "--profile", "paper", "--densities", "low"]
    argv += ["--episodes", "2", "--no-plots", "--no-progress"]
    model = str(ROOT / "models" / "frontier_policy.onnx")
    vargv = [model, "--worlds", "2", "--views", "1", "--no-progress"]
    with connect(address) as ray:
        assert ray.cluster_resources()["CPU"] == 2.0
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        assert evaluate_main([*argv, "--ray", address, "--out", str(tmp_path / "ray")]) == 0
        val_ray = tmp_path / "val_ray.json"
        assert validate_main([*vargv, "--ray", address, "--out", str(val_ray)]) == 0
    assert evaluate_main([*argv, "--workers", "1", "--out", str(tmp_path / "one")]) == 0
    got = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert got == json.loads((tmp_path / "one" / "summary.json").read_text())
    assert got["low"]["nearest"]["n"] == 2
    assert validate_main([*vargv, "--out", str(tmp_path / "val_one.json")]) == 0
    paths = [json.loads((tmp_path / f"val_{k}.json").read_text())["models"][model]["path_m"]
             for k in ("ray", "one")]  # fmt: skip
    assert paths[0] == paths[1]
    assert len(paths[0]) == 2
    print(f"evaluation and validation on the cluster: {time.monotonic() - start:.1f} s")

    # The sweep, with the worker node lost while both trials train.
    (tmp_path / "tiny.toml").write_text(TINY_SWEEP)
    out = tmp_path / "sweeps"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "training.sweep", "--config", str(tmp_path / "tiny.toml")]
    cmd += ["--out", str(out), "--ray", address, "--timeout-s", "600"]
    with (tmp_path / "sweep.log").open("w") as log:
        sweep = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            # Both trials train (one per node) and Tune has recorded a checkpoint of each
            # (the driver writes a trial's result.json as it takes in its reports).
            runs = out / "tiny" / "runs"
            _wait_for(
                lambda: len(_reported_steps(out / "tiny")) == 2, 300, "a checkpoint of both trials"
            )
            # Trials long enough (16 reports) that neither is done when its node goes: one
            # that had already finished could not show a resume (CI's first try, 256 steps).
            at_kill = _reported_steps(out / "tiny")
            assert max(at_kill) < TOTAL_STEPS, f"a trial finished before the kill: {at_kill}"
            killed = cluster.kill_node(1)
            assert killed
            print(f"worker node killed: {time.monotonic() - start:.1f} s ({len(killed)} processes)")
            assert sweep.wait(timeout=500) == 0, (tmp_path / "sweep.log").read_text()[-3000:]
        finally:
            if sweep.poll() is None:
                sweep.kill()
                sweep.wait(timeout=30)
    print(f"sweep finished: {time.monotonic() - start:.1f} s")
    rows = (out / "tiny" / "results.csv").read_text().splitlines()
    assert len(rows) == 3, rows
    from training.sweep_trial import restarts

    steps = [
        json.loads((d / "last_meta.json").read_text())["num_timesteps"] for d in runs.iterdir()
    ]
    assert sorted(steps) == [TOTAL_STEPS, TOTAL_STEPS]
    resumed = [s for d in runs.iterdir() for s in restarts(d)]
    # The lost trial went on from a checkpoint it had reported, not from scratch.
    assert len(resumed) == 1
    assert 64 <= resumed[0] < TOTAL_STEPS
    assert all(",done," in row for row in rows[1:]), rows
