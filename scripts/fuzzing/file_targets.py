"""File fuzz targets: the ONNX policy model and the MCAP flight log, edited from seeds.

Each input is a few byte edits of a seed file in ``scripts/fuzz_seeds`` (and maybe a run of
bytes spliced in), written to the target's scratch folder and loaded as a user's file would
be: ``OnnxPolicySelector`` (load, checks, trial run), ``read_log`` and ``plot_log``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fuzzing.harness import Reader, Target, fuzz_bytes, mutate

SEED_DIR = Path(__file__).resolve().parent.parent / "fuzz_seeds"


def _onnx_setup(tmp: Path) -> Any:
    return tmp, (SEED_DIR / "tiny_policy.onnx").read_bytes()


def edited(seed: bytes, data: bytes) -> bytes:
    """``seed`` with a few byte edits anywhere and maybe a run of bytes spliced in."""
    r = Reader(data)
    out = mutate(seed, r.edits(6))
    if r.u8() & 1:
        at, run = r.uint(3) % (len(out) + 1), r.chunk(16)
        out = out[:at] + run + out[at + len(run) :]
    return out


def _onnx_run(state: Any, edit: bytes) -> None:
    from flightstack.policy.onnx_selector import OnnxPolicySelector

    tmp, seed = state
    path = tmp / "model.onnx"
    path.write_bytes(edited(seed, edit))
    OnnxPolicySelector(path)


def _log_setup(tmp: Path) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    from flightstack.app import plots

    plots.save_map_png = lambda target, *a, **k: target  # drawing is not decoding: skip it
    return tmp, (SEED_DIR / "small_flight.mcap").read_bytes()


def _log_run(state: Any, edit: bytes) -> None:
    from flightstack.app import plots
    from flightstack.app.replay import read_log

    tmp, seed = state
    path = tmp / "flight.mcap"
    path.write_bytes(edited(seed, edit))
    read_log(path)
    plots.plot_log(path, tmp / "map.png")


TARGETS: tuple[Target, ...] = (
    Target(
        "onnx-model",
        "flightstack.policy.onnx_selector.OnnxPolicySelector (load, checks, trial run)",
        _onnx_setup,
        fuzz_bytes(64),
        _onnx_run,
        time_limit_s=5.0,
    ),
    Target(
        "flight-log",
        "flightstack.app.replay.read_log and flightstack.app.plots.plot_log (MCAP)",
        _log_setup,
        fuzz_bytes(64),
        _log_run,
        time_limit_s=5.0,
    ),
)
"""This family's targets, in ``--decoder all`` order: onnx-model, flight-log."""
