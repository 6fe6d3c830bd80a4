"""The C link-watchdog app's own host test: its rules, compiled from the shipped source.

``firmware_bridge/crazyflie/onboard_app/test`` compiles ``src/link_watchdog.c`` unchanged
against stand-in firmware headers and a 1 ms model of the commander, the high-level planner
and radiolink, and checks rules 1-7 (the emulator's ``sim_hil.onboard_app`` follows the same
rules: ``tests/unit/sim_hil/test_onboard_app.py``). Skipped where no C compiler is installed.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[3] / "firmware_bridge" / "crazyflie" / "onboard_app"


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")
def test_the_c_app_passes_its_host_test(tmp_path: Path) -> None:
    exe = tmp_path / "test_link_watchdog"
    flags = ["-O1", "-std=gnu11", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter"]
    subprocess.run(
        ["cc", *flags, "-Istub", "-o", str(exe), "test_link_watchdog.c", "-lm"],
        cwd=APP / "test", check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout[-2000:]
    assert run.stdout.strip().endswith("OK (0 failures)")
    assert "Link down for" in run.stdout
    assert "No setpoint for" in run.stdout
