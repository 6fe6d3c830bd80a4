"""A short soak: three SITL missions in this one process, nothing left behind between them.

The CI cut of ``scripts/soak.py`` (50 missions, memory included, is the script's job):
three consecutive missions (arena, low density, nearest frontier, 20x real time) flown
in-process by ``run_sitl``, each must complete and land; after the third, this process holds
no more Python or kernel threads, sockets, file descriptors, child processes, zombies or
logging handlers than after the second (the first one pays the one-off costs: imports,
numba's kernels, a library's ``NullHandler``). One link a test: a per-mission leak of that
link's bridge shows between missions 2 and 3. The probes themselves are checked on
hand-made cases.
"""

from __future__ import annotations

import importlib.util
import socket
import subprocess
import sys
import threading
from argparse import Namespace
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[2]


def _soak() -> ModuleType:
    spec = importlib.util.spec_from_file_location("soak_script", REPO / "scripts" / "soak.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


soak = _soak()
LEAKS = ("threads", "os_threads", "fds", "sockets", "children", "zombies", "log_handlers")


def test_the_probes_see_a_thread_a_socket_a_child_and_a_handler() -> None:
    # Arrange
    before = soak.resources(0.0)
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, name="soak-probe")
    thread.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    handler = soak.logging.NullHandler()
    soak.logging.getLogger("soak-probe").addHandler(handler)
    try:
        # Act
        during = soak.resources(0.0)
    finally:
        soak.logging.getLogger("soak-probe").removeHandler(handler)
        stop.set()
        thread.join(5.0)
        sock.close()
        child.kill()
        child.wait(5.0)
    after = soak.resources(0.0)
    # Assert
    assert during.threads == before.threads + 1
    assert "soak-probe" in during.thread_names
    assert during.os_threads == before.os_threads + 1
    assert during.sockets == before.sockets + 1
    assert during.fds >= before.fds + 1
    assert during.children == before.children + 1
    assert any(str(child.pid) in c for c in during.child_cmds)
    assert "soak-probe: NullHandler" in during.handler_names
    assert (after.threads, after.sockets, after.children, after.zombies) == (
        before.threads, before.sockets, before.children, before.zombies)  # fmt: skip


def test_a_zombie_is_counted_until_it_is_waited_for() -> None:
    # Arrange: a child that exits at once, not waited for yet
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        for _ in range(100):
            if soak.resources(0.05).zombies:
                break
        # Act
        zombie = soak.resources(0.0)
    finally:
        child.wait(5.0)
    # Assert
    assert zombie.zombies == 1
    assert zombie.children == 0
    assert soak.resources(0.0).zombies == 0


def _row(mission: int, **values: object) -> dict[str, object]:
    row: dict[str, object] = {"mission": mission, "rss_kib": 1000, "error": None,
                              "landed": True, "termination_reason": "complete", "collisions": 0,
                              "failed": False}  # fmt: skip
    row.update({k: 1 for k in soak.COUNTED})
    row.update(values)
    return row


def test_the_verdict_fails_a_leak_growth_or_failure_after_the_warm_up() -> None:
    # Arrange: warm-up of 2 (a one-off thread and 50 % growth there are allowed)
    clean = [_row(0), _row(1, threads=2, rss_kib=1500), _row(2, threads=2, rss_kib=1600)]
    leaky = [*clean[:2], _row(2, threads=3), _row(3, sockets=2)]
    grown = [*clean[:2], _row(2, threads=2, rss_kib=1650)]
    failed = [*clean[:2], _row(2, threads=2, rss_kib=1500, landed=False, failed=True)]
    # Act
    verdicts = [soak.verdict(rows, 2, 0.10) for rows in (clean, leaky, grown, failed)]
    # Assert
    assert verdicts[0]["ok"]
    assert verdicts[0]["rss_growth"] == pytest.approx(1 / 15, abs=1e-4)
    assert not verdicts[1]["ok"]
    assert verdicts[1]["above_baseline"] == {"threads": [2], "sockets": [3]}
    assert not verdicts[2]["ok"]
    assert verdicts[2]["rss_growth"] == 0.1
    assert not verdicts[3]["ok"]
    assert verdicts[3]["failures"] == [{"mission": 2, "why": "not landed"}]


@pytest.mark.sil
@pytest.mark.timeout(150)
@pytest.mark.parametrize("link", ["mavlink", "crazyflie"])
def test_three_missions_in_one_process_leave_nothing_behind(link: str, tmp_path: Path) -> None:
    # Arrange
    args = Namespace(link=link, profile="arena", density="low", selector="nearest",
                     speedup=20.0, timeout=60.0, out=tmp_path)  # fmt: skip
    before = soak.resources(0.0)
    # Act
    rows = [soak.fly_one(i, seed, args) for i, seed in enumerate((1, 2, 3))]
    # Assert
    assert [soak.failure(r) for r in rows] == ["", "", ""], rows
    second, third = rows[1], rows[2]
    grown = {k: (second[k], third[k]) for k in LEAKS if third[k] > second[k]}
    assert not grown, (grown, second["thread_names"], third["thread_names"], third["child_cmds"])
    assert third["children"] == 0
    assert third["zombies"] == 0
    assert third["threads"] <= before.threads  # every bridge, recorder and link thread ended
