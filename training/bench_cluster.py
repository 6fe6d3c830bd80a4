r"""An evaluation on local Ray clusters of 1 and N nodes: the README "More machines" speed-up.

Usage::

    python -m training.bench_cluster --nodes 2 --cpus-per-node 1 --episodes 10 \\
        --temp-dir /tmp/raybench --out runs/bench_cluster [--repeats 2]

For each node count (1, then ``--nodes``) it starts a cluster (``training.local_cluster``:
``ray start`` head and worker nodes, ``--cpus-per-node`` each), runs ``python -m
training.evaluate --methods nearest,random --profile default --densities low,medium,high
--ray ADDRESS`` once to warm the workers (numba's kernels, the cached env) and then
``--repeats`` times, stops the cluster, and prints the evaluation's wall time (``run.json``:
from connecting to the last result) per node count and the ratio. Every run must give the
same ``summary.json`` (the paired design); the bench fails otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from training.local_cluster import LocalCluster

_ROOT = Path(__file__).resolve().parents[1]


def _evaluate(address: str, episodes: int, out: Path) -> tuple[float, dict[str, object]]:
    """One evaluation command against ``address``: (its wall time in s, its summary)."""
    cmd = [sys.executable, "-m", "training.evaluate", "--methods", "nearest,random"]
    cmd += ["--profile", "default", "--densities", "low,medium,high", "--episodes", str(episodes)]
    cmd += ["--ray", address, "--out", str(out), "--no-plots", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(_ROOT)}
    subprocess.run(cmd, check=True, cwd=_ROOT, env=env, capture_output=True, timeout=1800)
    wall = float(json.loads((out / "run.json").read_text())["wall_s"])
    return wall, json.loads((out / "summary.json").read_text())


def bench(nodes: int, args: argparse.Namespace) -> tuple[list[float], dict[str, object]]:
    """Wall times of ``args.repeats`` evaluations on a ``nodes``-node cluster (after a warm-up)."""
    cluster = LocalCluster(args.temp_dir, nodes - 1, args.cpus_per_node)
    walls: list[float] = []
    summary: dict[str, object] = {}
    try:
        t0 = time.monotonic()
        cluster.start()
        print(f"{nodes} node(s) up in {time.monotonic() - t0:.1f} s")
        for k in range(args.repeats + 1):
            wall, summary = _evaluate(cluster.address, args.episodes, args.out / f"n{nodes}_{k}")
            print(f"  {nodes} node(s), run {k}{' (warm-up)' if k == 0 else ''}: {wall:.1f} s")
            if k > 0:
                walls.append(wall)
    finally:
        cluster.stop()
    return walls, summary


def main(argv: Sequence[str] | None = None) -> int:
    """Run the bench; 0 when every run agreed on the summary."""
    p = argparse.ArgumentParser(prog="python -m training.bench_cluster", description=__doc__)
    p.add_argument(
        "--nodes", type=int, default=2, help="nodes of the larger cluster (default: %(default)s)"
    )
    p.add_argument(
        "--cpus-per-node", type=int, default=1, help="--num-cpus per node (default: %(default)s)"
    )
    p.add_argument(
        "--episodes", type=int, default=10, help="episodes per density (default: %(default)s)"
    )
    p.add_argument(
        "--repeats", type=int, default=2, help="timed runs per cluster (default: %(default)s)"
    )
    p.add_argument(
        "--temp-dir",
        type=Path,
        default=Path("/tmp/raybench"),
        help="Ray temp dir (default: %(default)s)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/bench_cluster"),
        help="output folder (default: %(default)s)",
    )
    args = p.parse_args(argv)
    one, summary_one = bench(1, args)
    many, summary_many = bench(args.nodes, args)
    a, b = statistics.median(one), statistics.median(many)
    tasks = 2 * 3 * args.episodes
    print(f"{tasks} episodes: 1 node {a:.1f} s, {args.nodes} nodes {b:.1f} s (medians of "
          f"{args.repeats}; {args.cpus_per_node} CPU per node): speed-up {a / b:.2f}x")  # fmt: skip
    same = summary_one == summary_many
    print(f"summary.json identical across node counts: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
