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

pytestmark = [pytest.mark.training, pytest.mark.timeout(400)]
ROOT = Path(__file__).resolve().parents[2]
TINY_SWEEP = """
name = "tiny"
max_failures = 2

[fixed]
env_kind = "toy"
toy_size = 36
total_steps = 384
n_steps = 64
batch_size = 64
n_epochs = 1
checkpoint_every = 128
eval_every = 192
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


def _python(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout, check=False)  # fmt: skip


def _wait_for(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def test_two_nodes_evaluate_and_a_sweep_survives_a_lost_node(
    two_nodes: LocalCluster, tmp_path: Path
) -> None:
    cluster = two_nodes
    address = cluster.address
    start = time.monotonic()
    # The evaluation command on the cluster gives the in-process figures.
    argv = ["--methods", "nearest", "--profile", "paper", "--densities", "low"]
    argv += ["--episodes", "2", "--no-plots", "--no-progress"]
    done = _python("-m", "training.evaluate", *argv, "--ray", address,
                   "--out", str(tmp_path / "ray"), timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert evaluate_main([*argv, "--workers", "1", "--out", str(tmp_path / "one")], print) == 0
    got = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert got == json.loads((tmp_path / "one" / "summary.json").read_text())
    assert got["low"]["nearest"]["n"] == 2
    # Validation too: one (world, model) per task, the same paths as in-process.
    model = str(ROOT / "models" / "frontier_policy.onnx")
    vargv = [model, "--worlds", "2", "--views", "1", "--no-progress"]
    done = _python("-m", "training.validate", *vargv, "--ray", address,
                   "--out", str(tmp_path / "val_ray.json"), timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert validate_main([*vargv, "--out", str(tmp_path / "val_one.json")], print) == 0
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
    cmd += ["--out", str(out), "--ray", address, "--timeout-s", "300"]
    with (tmp_path / "sweep.log").open("w") as log:
        sweep = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            runs = out / "tiny" / "runs"
            _wait_for(lambda: len(list(runs.glob("*/last_meta.json"))) == 2, 200, "2 checkpoints")
            killed = cluster.kill_node(1)
            assert killed
            print(f"worker node killed: {time.monotonic() - start:.1f} s ({len(killed)} processes)")
            assert sweep.wait(timeout=300) == 0, (tmp_path / "sweep.log").read_text()[-3000:]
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
    assert sorted(steps) == [384, 384]
    resumed = [s for d in runs.iterdir() for s in restarts(d)]
    # The lost trial went on from a checkpoint it had reported, not from scratch.
    assert len(resumed) == 1
    assert 128 <= resumed[0] < 384
    assert all(",done," in row for row in rows[1:]), rows
