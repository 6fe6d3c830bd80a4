"""Benchmark one policy decision: encoder + onnxruntime vs torch eager, single thread.

Usage::

    python -m training.bench_policy [--model models/frontier_policy.onnx] [--iters 300]
        [--views 2]

Without ``--model`` a freshly initialised 200x200 policy is exported to a temporary file
(latency does not depend on the weights). The observation is a realistic 200x200 grid (a
20 m arena at 0.1 m: a mapped disc with poles, the rest unknown) with 40 frontiers, encoded
by ``flightstack.exploration.observation.encode`` exactly as in flight. Everything runs on
one thread (onnxruntime intra-op 1, ``torch.set_num_threads(1)``) and, with ``--pin``
(default), on one core. Prints p50/p99 in milliseconds of: encode, ORT inference and the
ORT decision (``OnnxPolicySelector.select``: encode + inference + argmax) with one view and
with ``--views`` symmetric views (the runtime's default), and torch eager inference, all in
the same run; the budget is 10 ms p99 for the ORT decision with ``--views``.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.observation import DEFAULT_VIEWS, ObservationSpec, check_views, encode
from flightstack.exploration.selectors import SelectionContext
from flightstack.mapping import CellState
from flightstack.policy import OnnxPolicySelector
from flightstack.policy import spec as contract
from training.export import export_onnx
from training.policies.policy import build_policy

BUDGET_MS = 10.0


def synthetic_scene(rng: np.random.Generator, n_frontiers: int = 40) -> SelectionContext:
    """A 200x200 map: a 6 m mapped disc with 30 poles, frontiers on its rim."""
    spec = GridSpec.centered(20.0, 0.1)
    rows, cols = np.mgrid[0 : spec.rows, 0 : spec.cols]
    x, y = spec.cell_to_world(rows, cols)
    states = np.full(spec.shape, CellState.UNKNOWN, dtype=np.int8)
    states[np.hypot(x - 1.0, y + 0.5) < 6.0] = CellState.FREE
    for px, py in rng.uniform(-9.0, 9.0, size=(30, 2)):
        states[np.hypot(x - px, y - py) < 0.15] = CellState.OCCUPIED
    frontiers = []
    for i, angle in enumerate(np.linspace(0.0, 2.0 * math.pi, n_frontiers, endpoint=False)):
        gx, gy = 1.0 + 5.8 * math.cos(angle), -0.5 + 5.8 * math.sin(angle)
        cell = spec.cell_of(gx, gy)
        frontiers.append(Frontier(cell, spec.center_of(*cell), (gx, gy), 12, i))
    return SelectionContext(
        states=states, spec=spec, frontiers=frontiers, pose=Pose(1.0, -0.5), rng=rng
    )


def percentiles_ms(fn: Callable[[], object], iters: int, warmup: int = 20) -> tuple[float, float]:
    """(p50, p99) wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    times = np.empty(iters)
    for i in range(iters):
        start = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - start
    return float(np.percentile(times, 50) * 1e3), float(np.percentile(times, 99) * 1e3)


def _random_model(spec: ObservationSpec, directory: Path) -> Path:
    path = directory / "bench_policy.onnx"
    policy = build_policy(spec.size, spec.max_frontiers)
    meta = {
        contract.META_FORMAT: contract.FORMAT_VERSION,
        contract.META_SPEC_JSON: spec.to_json(),
        contract.META_SPEC_FINGERPRINT: spec.fingerprint(),
        contract.META_NUM_TIMESTEPS: "0",
    }
    export_onnx(policy, path, meta)
    return path


def run(
    model: Path | None, iters: int, views: int = DEFAULT_VIEWS
) -> list[tuple[str, float, float]]:
    """Measure every stage; returns (name, p50 ms, p99 ms) rows, the budgeted decision last."""
    torch.set_num_threads(1)
    spec = ObservationSpec()
    ctx = synthetic_scene(np.random.default_rng(0))
    with tempfile.TemporaryDirectory() as tmp:
        path = model if model is not None else _random_model(spec, Path(tmp))
        single = OnnxPolicySelector(path, spec, threads=1, views=1)
        selector = OnnxPolicySelector(path, spec, threads=1, views=views)
        obs = encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, spec)
        policy = build_policy(spec.size, spec.max_frontiers)
        tensors = (
            torch.as_tensor(np.array(obs.map_u8))[None],
            torch.as_tensor(np.array(obs.features))[None],
            torch.as_tensor(np.array(obs.mask))[None],
        )

        def torch_eager() -> object:
            with torch.inference_mode():
                return policy.logits_and_value(*tensors)

        rows = [
            (
                "encode (numpy)",
                *percentiles_ms(
                    lambda: encode(ctx.states, ctx.spec, ctx.frontiers, ctx.pose, spec), iters
                ),
            ),
            ("ORT inference, 1 view", *percentiles_ms(lambda: single.scores(obs), iters)),
            ("torch eager inference, 1 view", *percentiles_ms(torch_eager, iters)),
            ("ORT decision, 1 view", *percentiles_ms(lambda: single.select(ctx), iters)),
            (f"ORT inference, {views} views", *percentiles_ms(lambda: selector.scores(obs), iters)),
            (
                f"ORT decision (encode + inference), {views} views",
                *percentiles_ms(lambda: selector.select(ctx), iters),
            ),
        ]
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns 0, or 1 when the ORT decision misses the budget."""
    parser = argparse.ArgumentParser(
        prog="python -m training.bench_policy", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--model", type=Path, default=None, help="exported .onnx (default: random init)"
    )
    parser.add_argument(
        "--iters", type=int, default=300, help="timed decisions per figure (default: %(default)s)"
    )
    parser.add_argument(
        "--views",
        type=int,
        default=DEFAULT_VIEWS,
        help="symmetric views of the budgeted decision: 1, 2, 4 or 8 (default: %(default)s)",
    )
    parser.add_argument("--no-pin", action="store_true", help="do not pin the process to one core")
    args = parser.parse_args(argv)
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    rows = run(args.model, args.iters, check_views(args.views))
    print(f"{'stage (200x200, K=64, 40 frontiers, 1 thread)':<48s} {'p50 ms':>8s} {'p99 ms':>8s}")
    for name, p50, p99 in rows:
        print(f"{name:<48s} {p50:8.2f} {p99:8.2f}")
    decision_p99 = rows[-1][2]
    verdict = "within" if decision_p99 <= BUDGET_MS else "OVER"
    print(f"ORT decision p99 {decision_p99:.2f} ms: {verdict} the {BUDGET_MS:.0f} ms budget")
    return 0 if decision_p99 <= BUDGET_MS else 1


if __name__ == "__main__":
    raise SystemExit(main())
