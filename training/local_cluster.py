r"""A multi-node Ray cluster on this one machine, started with Ray's own ``ray start``.

For the two-node CI test and the speed-up bench of README "More machines"::

    python -m training.local_cluster start --temp-dir /tmp/rayc --nodes 2 --cpus-per-node 1
    python -m training.evaluate ... --ray 127.0.0.1:PORT      # the address it printed
    python -m training.local_cluster stop --temp-dir /tmp/rayc

The head (``ray start --head``) and each worker node (``ray start --address``) get their own
free ports (no Ray default port, so it does not meet another Ray on the machine), the node
address 127.0.0.1, no dashboard, and the one ``--temp-dir``. ``stop`` ends exactly the
processes of that temp dir (those naming it on their command line, and their descendants:
the raylets' workers and agents) by PID, never ``ray stop`` (which ends every Ray of the
machine). ``kill_node`` kills one worker node's raylet and everything under it at once, as a
lost machine would.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Final

from flightstack.core.errors import ConfigError

#: Per-node ports, besides the worker port range.
_NODE_PORTS: Final[tuple[str, ...]] = (
    "--node-manager-port",
    "--object-manager-port",
    "--dashboard-agent-listen-port",
    "--dashboard-agent-grpc-port",
    "--runtime-env-agent-port",
    "--metrics-export-port",
)
_WORKER_PORTS: Final[int] = 40
#: Ray's health check of the nodes: a killed node is declared dead after about 3 s
#: (default 5 failures x 3 s), so its tasks are retried elsewhere sooner.
HEALTH_ENV: Final[dict[str, str]] = {
    "RAY_health_check_period_ms": "1000",
    "RAY_health_check_failure_threshold": "3",
}


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _free_range(width: int) -> int:
    """The first of ``width`` consecutive ports of which a sample is free (above 20000)."""
    for _ in range(50):
        first = free_port()
        if 20_000 <= first <= 65_000 - width:
            return first
    return 45_000


def ray_command() -> str:
    """The ``ray`` command of this Python's environment.

    Raises:
        ConfigError: Ray is not installed here.
    """
    beside = Path(sys.executable).parent / "ray"
    found = str(beside) if beside.exists() else shutil.which("ray")
    if found is None:
        raise ConfigError("no 'ray' command: pip install 'forest-explorer[ray]'")
    return found


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _parents() -> dict[int, int]:
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            out[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    return out


def _ancestors(pid: int, parents: dict[int, int]) -> set[int]:
    """``pid`` and its parent, grandparent... up to init."""
    found = set()
    while pid > 1 and pid not in found:
        found.add(pid)
        pid = parents.get(pid, 0)
    return found


def descendants(roots: Sequence[int]) -> list[int]:
    """``roots`` and every process below them (from ``/proc``)."""
    parents = _parents()
    found, frontier = set(roots), list(roots)
    while frontier:
        pid = frontier.pop()
        for child, parent in parents.items():
            if parent == pid and child not in found:
                found.add(child)
                frontier.append(child)
    return sorted(found)


def _kill(pids: Sequence[int], sig: int) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, sig)


class LocalCluster:
    """A head and ``workers`` worker nodes on this machine (module docstring).

    Args:
        temp_dir: Ray's root temp dir for every node (short: Ray's socket paths live there).
        workers: Worker nodes besides the head.
        cpus_per_node: ``--num-cpus`` of each node.
        niceness: ``nice`` increment of every Ray process (on top of the caller's).
        timeout_s: Cap on each ``ray start``, s.
    """

    def __init__(
        self,
        temp_dir: Path,
        workers: int = 1,
        cpus_per_node: int = 1,
        niceness: int = 0,
        timeout_s: float = 120.0,
    ) -> None:
        if len(str(temp_dir)) > 40:
            raise ConfigError(f"--temp-dir {temp_dir}: keep it under 40 characters (Ray sockets)")
        self.temp_dir = temp_dir
        self.workers = workers
        self.cpus_per_node = cpus_per_node
        self.niceness = niceness
        self.timeout_s = timeout_s
        self.port = 0
        self.node_manager_ports: list[int] = []

    @property
    def address(self) -> str:
        """The head's ``HOST:PORT`` for ``--ray`` and ``ray.init``."""
        return f"127.0.0.1:{self.port}"

    def _ray_start(self, args: list[str]) -> None:
        manager = free_port()
        ports = [manager] + [free_port() for _ in _NODE_PORTS[1:]]
        first = _free_range(_WORKER_PORTS)
        cmd = ["nice", "-n", str(self.niceness), ray_command(), "start", *args]
        cmd += ["--node-ip-address", "127.0.0.1", "--temp-dir", str(self.temp_dir)]
        cmd += ["--num-cpus", str(self.cpus_per_node), "--disable-usage-stats"]
        cmd += [item for flag, port in zip(_NODE_PORTS, ports, strict=True)
                for item in (flag, str(port))]  # fmt: skip
        cmd += ["--min-worker-port", str(first), "--max-worker-port", str(first + _WORKER_PORTS)]
        env = {**os.environ, **HEALTH_ENV}
        done = subprocess.run(
            cmd, capture_output=True, text=True, timeout=self.timeout_s, env=env, check=False
        )
        if done.returncode != 0:
            # Ray gives a raylet 30 s to register (not configurable): on a loaded machine a
            # node can miss that. Its processes are ended before anything else is tried.
            _kill(self._node_pids(manager), signal.SIGKILL)
            tail = done.stderr.strip().splitlines()[-1:] or ["no output"]
            raise ConfigError(f"ray start failed ({done.returncode}): {tail[0]}")
        self.node_manager_ports.append(manager)

    def _start_node(self, args: list[str], tries: int = 3) -> None:
        for attempt in range(tries):
            try:
                self._ray_start(args)
                return
            except ConfigError:
                if attempt == tries - 1:
                    self.stop()
                    raise

    def start(self) -> str:
        """Start the head, then the worker nodes; returns the address."""
        self.temp_dir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        head = ["--head", "--port", str(self.port), "--include-dashboard=false"]
        head += ["--dashboard-port", str(free_port())]
        head += ["--ray-client-server-port", str(free_port())]
        self._start_node(head)
        for _ in range(self.workers):
            self._start_node(["--address", self.address])
        return self.address

    def pids(self) -> list[int]:
        """Every process of this cluster and their descendants.

        Those naming the temp dir, or the head's GCS port as their ``--address`` (the Ray
        client server names only that).
        """
        temp = str(self.temp_dir)
        if not self.port:  # a cluster started by another process: Ray wrote its address
            with contextlib.suppress(OSError, ValueError):
                text = (self.temp_dir / "ray_current_cluster").read_text()
                self.port = int(text.strip().rsplit(":", 1)[1])
        gcs = re.compile(rf"--(gcs-)?address=[\w.]+:{self.port}(\D|$)") if self.port else None
        parents = _parents()
        spared = _ancestors(os.getpid(), parents)  # this process and whoever started it
        roots = []
        for pid in parents:
            if pid in spared:
                continue
            line = _cmdline(pid)
            if temp in line or (gcs is not None and "ray" in line and gcs.search(line)):
                roots.append(pid)
        return [p for p in descendants(roots) if p not in spared]

    def raylet_pid(self, node: int) -> int:
        """The raylet of node ``node`` (0: the head, 1...: the worker nodes).

        Raises:
            ConfigError: No such raylet running.
        """
        flag = f"--node_manager_port={self.node_manager_ports[node]}"
        for pid in self.pids():
            line = _cmdline(pid)
            if "raylet/raylet" in line and flag in line:
                return pid
        raise ConfigError(f"no raylet of node {node} is running")

    def _node_pids(self, node_manager_port: int) -> list[int]:
        flag = f"--node_manager_port={node_manager_port}"
        raylets = [p for p in self.pids() if flag in _cmdline(p)]
        return descendants(raylets) if raylets else []

    def kill_node(self, node: int) -> list[int]:
        """SIGKILL node ``node``'s raylet and all below it (its workers, its agents)."""
        pids = descendants([self.raylet_pid(node)])
        _kill(pids, signal.SIGKILL)
        return pids

    def stop(self, grace_s: float = 5.0) -> None:
        """End every process of the cluster: SIGTERM, then SIGKILL after ``grace_s``."""
        pids = self.pids()
        _kill(pids, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in pids):
            time.sleep(0.2)
        # SIGKILL whatever is left, until nothing is: a process still dying, or one a node
        # spawned while it shut down, is still listed for a moment (CI saw two of them).
        deadline = time.monotonic() + grace_s
        while (left := self.pids()) and time.monotonic() < deadline:
            _kill(left, signal.SIGKILL)
            time.sleep(0.2)


@contextlib.contextmanager
def running(temp_dir: Path, workers: int = 1, cpus_per_node: int = 1) -> Iterator[LocalCluster]:
    """A started cluster for the block, stopped at its end whatever happens."""
    cluster = LocalCluster(temp_dir, workers, cpus_per_node)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()


def main(argv: Sequence[str] | None = None) -> int:
    """``start`` prints the address; ``stop`` ends the cluster of ``--temp-dir``."""
    p = argparse.ArgumentParser(prog="python -m training.local_cluster", description=__doc__)
    p.add_argument("action", choices=("start", "stop"), help="start or stop the cluster")
    p.add_argument("--temp-dir", type=Path, required=True, help="Ray temp dir (< 40 chars)")
    p.add_argument(
        "--nodes", type=int, default=2, help="nodes including the head (default: %(default)s)"
    )
    p.add_argument(
        "--cpus-per-node",
        type=int,
        default=1,
        help="--num-cpus of each node (default: %(default)s)",
    )
    args = p.parse_args(argv)
    cluster = LocalCluster(args.temp_dir, args.nodes - 1, args.cpus_per_node)
    try:
        if args.action == "stop":
            cluster.stop()
            return 0
        print(cluster.start())  # noqa: T201 - the address is the command's output
    except ConfigError as e:
        print(f"local_cluster: {e}", file=sys.stderr)  # noqa: T201
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
