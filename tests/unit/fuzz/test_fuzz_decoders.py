"""A short fuzz run of every decoder (``scripts/fuzz.py``): no crash, no hang.

The full run (100,000 inputs per decoder) is ``python scripts/fuzz.py --decoder all``; this is
its CI slice, a few hundred inputs each, plus checks that the harness does see a crash and a
hang when there is one.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import strategies as st

from tests.script_loader import load_script

INPUTS = 200
NOT_YET: dict[str, str] = {}
"""Decoders left out of the CI slice, with the reason (none: every decoder is in)."""


def _load(name: str) -> Any:
    return load_script(name)


fuzz = _load("fuzz")
targets = sys.modules["fuzz_targets"]


@pytest.mark.parametrize("name", [n for n in targets.TARGETS if n not in NOT_YET])
def test_decoder_survives_a_short_fuzz_run(name: str, tmp_path: Path) -> None:
    report = fuzz.fuzz(targets.TARGETS[name], INPUTS, 0, tmp_path)
    assert report.inputs == INPUTS
    assert report.samples == []
    assert (report.crashes, report.hangs) == (0, 0)


def test_every_decoder_of_the_issue_is_a_target() -> None:
    wanted = {"mavlink-emulator", "mavlink-bridge", "crtp-emulator", "crtp-bridge",
              "can-emulator", "can-bridge", "faults-toml", "mission-toml", "flight-toml",
              "onnx-model", "flight-log"}  # fmt: skip
    assert wanted <= set(targets.TARGETS)


def _toy(run: Any, limit_s: float = 2.0) -> Any:
    return targets.Target("toy", "a decoder with a bug", lambda tmp: None,
                          st.binary(max_size=8), run, time_limit_s=limit_s)  # fmt: skip


def test_the_harness_counts_a_crash_and_keeps_going(tmp_path: Path) -> None:
    def run(_state: Any, data: bytes) -> None:
        if data[:1] == b"\x00":
            raise KeyError("a bug")
        if data[:1] == b"\x01":
            raise targets.FlightstackError("documented refusal")

    report = fuzz.fuzz(_toy(run), 200, 0, tmp_path)
    assert report.inputs == 200
    assert report.crashes > 0
    assert report.rejected > 0
    assert report.samples[0]["signature"].startswith("KeyError")


def test_the_harness_counts_a_hang(tmp_path: Path) -> None:
    def run(_state: Any, data: bytes) -> None:
        while len(data) < 100:  # spins on the CPU until SIGPROF interrupts it
            pass

    report = fuzz.fuzz(_toy(run, limit_s=0.05), 3, 0, tmp_path)
    assert report.hangs == 3
    assert report.crashes == 0


def test_a_boundary_that_swallows_an_error_is_a_crash(tmp_path: Path) -> None:
    def run(_state: Any, data: bytes) -> None:
        try:
            raise IndexError("handler bug")
        except IndexError as e:
            targets.reraise("handler_error", "toy", e)

    report = fuzz.fuzz(_toy(run), 5, 0, tmp_path)
    assert report.crashes == 5
    assert "SwallowedError" in report.samples[0]["signature"]
