r"""Average the weights of several snapshots of one run (stochastic weight averaging).

Usage::

    python -m training.average runs/NAME/snapshots/eval_00065536.pt \\
        runs/NAME/snapshots/eval_00073728.pt ... --out runs/NAME/snapshots/avg_65536_106496.pt

The snapshots (fp16 weights written by ``--eval-snapshots``) must come from one run, late
enough that they sit in one basin (a low, decaying learning rate): the element-wise mean of
their parameters is then usually at least as good as each of them, and less noisy. The
output is fp16 weights like its inputs, with a ``.json`` sidecar (the step count of the
newest input, the inputs), so ``python -m training.export`` and ``training.validate`` take it
as they take a snapshot. Integer buffers are not averaged: they must agree.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from flightstack.core.errors import ConfigError
from training.callbacks import read_weights, weights_steps


def average_states(states: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The element-wise mean of floating tensors (computed in float32, stored in their dtype).

    Raises:
        ConfigError: Fewer than two states, or states with other names, shapes or buffers.
    """
    if len(states) < 2:
        raise ConfigError("averaging needs at least two snapshots")
    names = list(states[0])
    if any(set(s) != set(names) for s in states[1:]):
        raise ConfigError("snapshots hold different parameter names: not the same network")
    out: dict[str, torch.Tensor] = {}
    # Names that alias one storage in every input (SB3's shared features extractor) stay
    # one tensor, so the file keeps its ~8 MB.
    shared: dict[tuple[int, ...], torch.Tensor] = {}
    for name in names:
        tensors = [s[name] for s in states]
        first = tensors[0]
        if any(t.shape != first.shape for t in tensors):
            raise ConfigError(f"snapshots disagree on {name!r}: not the same network")
        if first.is_floating_point():
            key = tuple(t.data_ptr() for t in tensors)
            if key not in shared:
                shared[key] = torch.stack([t.float() for t in tensors]).mean(dim=0).to(first.dtype)
            out[name] = shared[key]
        else:
            if any(not torch.equal(t, first) for t in tensors):
                raise ConfigError(f"snapshots disagree on the integer buffer {name!r}")
            out[name] = first.clone()
    return out


def average_files(inputs: Sequence[Path], out: Path) -> int:
    """Average ``inputs`` into ``out`` (+ its ``.json`` sidecar); returns the step count."""
    if len(set(map(str, inputs))) != len(inputs):
        raise ConfigError("a snapshot is named twice")
    steps = [weights_steps(p) for p in inputs]
    state = average_states([read_weights(p) for p in inputs])
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".partial")
    torch.save(state, tmp)
    tmp.replace(out)
    sidecar = {
        "num_timesteps": max(steps),
        "averaged": [
            {"path": str(p), "num_timesteps": s} for p, s in zip(inputs, steps, strict=True)
        ],
    }
    out.with_suffix(".json").write_text(json.dumps(sidecar, indent=1))
    return max(steps)


def main(argv: Sequence[str] | None = None, printer: Callable[[str], None] = print) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m training.average", description=__doc__.split("\n")[0]
    )
    parser.add_argument("snapshots", type=Path, nargs="+", help="fp16 weights (.pt) of one run")
    parser.add_argument("--out", type=Path, required=True, help="output .pt (sidecar beside it)")
    args = parser.parse_args(argv)
    try:
        if args.out.suffix != ".pt":
            raise ConfigError(f"--out must end in .pt, got {args.out}")
        steps = average_files(args.snapshots, args.out)
    except ConfigError as e:
        printer(f"average failed: {e}")
        return 1
    printer(f"wrote {args.out}: mean of {len(args.snapshots)} snapshots (newest at {steps} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
