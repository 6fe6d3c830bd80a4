"""The load test's garbage generator, port discovery and setpoint-rate measure."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.script_loader import load_script


def _script(name: str) -> Any:
    return load_script(name)


flood = _script("load_flood")
load_test = _script("load_test")


def test_garbage_lengths_and_kinds() -> None:
    rng = np.random.default_rng(1)
    grams = [flood.garbage(rng) for _ in range(3000)]
    assert all(1 <= len(g) <= flood.MAX_LEN for g in grams)
    assert sum(g[0] == flood.MAVLINK2_MAGIC for g in grams) > 500  # MAVLink-looking ones
    assert sum(len(g) <= 31 and g[0] & 0x0C == 0x0C for g in grams) > 500  # CRTP-looking
    assert len(set(grams)) > 2900


def test_no_garbage_parses_as_mavlink() -> None:
    rng = np.random.default_rng(2)
    mav = mavlink2.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    good = 0
    for _ in range(3000):
        try:
            msgs = mav.parse_buffer(flood.garbage(rng)) or []
        except mavlink2.MAVError:
            msgs = []
        bad = (mavlink2.MAVLink_bad_data, mavlink2.MAVLink_unknown)  # unknown: no CRC check
        good += sum(not isinstance(m, bad) for m in msgs)
        mav.buf, mav.buf_index = bytearray(), 0  # one datagram at a time
    assert good == 0


def test_parse_proc_udp_keeps_loopback_sockets() -> None:
    text = (
        "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  "
        "timeout inode ref pointer drops\n"
        "  1: 0100007F:3039 00000000:0000 07 00000000:00000000 00:00000000 00000000  1000 "
        "0 4242 2 0000000000000000 0\n"
        "  2: 0A000001:3039 00000000:0000 07 00000000:00000000 00:00000000 00000000  1000 "
        "0 4343 2 0000000000000000 0\n"
        "  3: 00000000:D431 00000000:0000 07 00000000:00000000 00:00000000 00000000  1000 "
        "0 4444 2 0000000000000000 0\n"
    )
    assert flood.parse_proc_udp(text) == {4242: 12345, 4444: 54321}


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="Linux /proc")
def test_udp_ports_and_process_tree_find_a_childs_socket() -> None:
    code = ("import socket,time;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);"
            "s.bind(('127.0.0.1',0));print(s.getsockname()[1],flush=True);"
            "time.sleep(20)")  # fmt: skip
    wrapper = subprocess.Popen(  # a shell whose child holds the socket: a tree of two
        ["sh", "-c", f'{sys.executable} -c "{code}"; true'], stdout=subprocess.PIPE, text=True
    )
    try:
        assert wrapper.stdout is not None
        port = int(wrapper.stdout.readline())
        tree = flood.process_tree(wrapper.pid)
        assert len(tree) == 2
        assert tree[0] == wrapper.pid
        found = flood.udp_ports(tree)
        assert port in found
        assert found[port] != wrapper.pid
        assert port not in flood.udp_ports([wrapper.pid])
    finally:
        for pid in reversed(flood.process_tree(wrapper.pid)):  # the child, then the shell
            os.kill(pid, 9)
        wrapper.wait(timeout=5)
        wrapper.stdout.close()


@pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="Linux /proc")
def test_flooder_sends_at_its_rate_to_the_tree_and_stops() -> None:
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b,
    ):
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        ports = [a.getsockname()[1], b.getsockname()[1]]
        f = flood.Flooder(os.getpid(), rate_hz=500.0, max_s=1.0, seed=3).start()
        time.sleep(1.5)  # it stops by itself after max_s
        assert not f._thread.is_alive()
        f.stop()
    assert f.own_port not in f.sent  # never itself
    for port in ports:
        assert 300 <= f.sent[port] <= 700, f.sent  # about 500/s for 1 s, a loaded host
    assert f.total <= f.max_datagrams


def test_setpoint_rates_mean_and_worst_window() -> None:
    steady = [i * 0.05 for i in range(200)]  # 20 Hz for 10 s
    mean, worst = load_test.setpoint_rates(steady)
    assert mean == pytest.approx(20.0)
    assert worst >= 19.0
    gappy = [t for t in steady if not 4.0 <= t < 4.6]  # a 0.6 s hole
    mean2, worst2 = load_test.setpoint_rates(gappy)
    assert worst2 <= 9.0 < mean2
    assert load_test.setpoint_rates([1.0]) == (0.0, 0.0)


def test_verdict_uses_the_bench_target_or_the_baseline() -> None:
    def row(p99: float, worst: float = 25.0) -> dict[str, Any]:
        return {"completed": True, "landed": True, "collisions": 0,
                "setpoint_worst_1s_hz": worst, "latency_ms": {"p99": p99}}  # fmt: skip

    assert all(load_test.verdict(row(12.0), row(29.0)).values())
    assert not load_test.verdict(row(12.0), row(31.0))["latency"]
    assert all(load_test.verdict(row(40.0), row(49.0)).values())  # a slow host's own baseline
    assert not load_test.verdict(row(40.0), row(51.0))["latency"]
    assert not load_test.verdict(row(12.0), row(12.0, worst=19.0))["setpoints_20hz"]
