"""Fan independent tasks out over a Ray cluster: the adapter of ``ray`` (Tune's: ``sweep``).

``--ray ADDRESS`` of ``training.evaluate``, ``training.validate`` and
``scripts/sitl_acceptance.py`` ends here. ``ADDRESS`` is ``local`` (start a private
single-node Ray on this machine for the run, stopped at its end), ``auto`` (the cluster this
machine's ``ray start`` joined) or a head node's ``HOST:PORT`` (``ray start --head --port
PORT`` printed it).

Workers import the driver's copy of the project: the job's ``runtime_env`` puts its root on
their ``PYTHONPATH``, so they run the driver's code (not whatever version is installed on
the node) and reuse numba's compiled kernels cached beside the sources. Paths inside tasks
(the project, models, output folders) must therefore be readable on every node at the same
path: the same machine, or a shared file system. For nodes without that, set
``FOREST_RAY_SHIP_CODE=1``: the packages then travel with the job (``py_modules``, cached on
the cluster by content hash), at the price of compiling the numba kernels once per worker
process (about 30 s measured here).

A task is a function of one picklable argument defined in an importable module (never in
``__main__``: a worker could not find it). A task lost with its node is run again elsewhere
(``MAX_RETRIES``); the results come back in the order of the inputs.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Final, TypeVar

from tqdm import tqdm

from flightstack.core.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

#: Our packages, shipped to the workers with every job.
PACKAGES: Final[tuple[str, ...]] = ("flightstack", "firmware_bridge", "sim_hil", "training")
#: How often a task lost with its node (or its worker process) is run again.
MAX_RETRIES: Final[int] = 3
#: Set to 1 to ship the packages with the job instead of importing them from the shared path.
SHIP_CODE_ENV: Final[str] = "FOREST_RAY_SHIP_CODE"
_ROOT: Final[Path] = Path(__file__).resolve().parents[1]
_EXCLUDES: Final[list[str]] = ["__pycache__", "*.pyc"]


def import_ray() -> Any:
    """The ``ray`` module, or a one-line error saying how to install it.

    Raises:
        ConfigError: Ray is not installed.
    """
    try:
        import ray
    except ImportError as e:
        raise ConfigError(
            "--ray needs the optional 'ray' extra: pip install 'forest-explorer[ray]'"
        ) from e
    return ray


def runtime_env(ship_code: bool | None = None) -> dict[str, Any]:
    """The job's ``runtime_env``: the project root on ``PYTHONPATH``, or the packages shipped.

    Args:
        ship_code: Ship the packages as ``py_modules``; None reads ``FOREST_RAY_SHIP_CODE``.
    """
    if ship_code is None:
        ship_code = os.environ.get(SHIP_CODE_ENV, "") not in ("", "0")
    if ship_code:
        return {"py_modules": [str(_ROOT / p) for p in PACKAGES], "excludes": list(_EXCLUDES)}
    # The scripts folder too: its scripts import each other by name, and a script's Ray
    # tasks are found by its module name (scripts/sitl_acceptance.py).
    return {"env_vars": {"PYTHONPATH": os.pathsep.join([str(_ROOT), str(_ROOT / "scripts")])}}


@contextlib.contextmanager
def connect(address: str) -> Iterator[Any]:
    """Connect this process to the cluster at ``address`` for the block; yields ``ray``.

    Already connected (a caller's own ``ray.init``): the connection is used and kept.

    Raises:
        ConfigError: Ray missing, or no cluster reachable at ``address``.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address not in ("local", "auto"):
        check_reachable(address)
    kwargs: dict[str, Any] = {"log_to_driver": False, "runtime_env": runtime_env()}
    if address == "local":
        kwargs["include_dashboard"] = False
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"--ray {address}: no Ray cluster reachable ({first})") from e
    try:
        yield ray
    finally:
        ray.shutdown()


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a ``HOST:PORT`` nobody listens on (``ray.init`` would retry for minutes).

    Raises:
        ConfigError: Not ``HOST:PORT``, or no TCP listener there within ``timeout_s``.
    """
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--ray {address!r}: expected 'local', 'auto' or HOST:PORT")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise ConfigError(f"--ray {address}: no Ray head listening there ({e})") from e


def check_task(fn: Callable[..., Any]) -> None:
    """Refuse a task function that a worker could not import by name.

    Raises:
        ConfigError: ``fn`` is defined in ``__main__`` or is not a module-level function.
    """
    module = getattr(fn, "__module__", None)
    qualname = getattr(fn, "__qualname__", "")
    if module in (None, "__main__") or "<locals>" in qualname:
        raise ConfigError(
            f"Ray task {qualname or fn!r} must be a module-level function of an importable "
            f"module, not of {module!r}"
        )


def ray_map(
    fn: Callable[[T], R],
    items: Sequence[T],
    address: str,
    timeout_s: float,
    progress: bool = True,
    desc: str = "tasks",
) -> list[R]:
    """``[fn(x) for x in items]``, one Ray task per item (one CPU each), in input order.

    Args:
        fn: The task (``check_task``).
        items: Its arguments, one per task.
        address: ``local``, ``auto`` or ``HOST:PORT`` (module docstring).
        timeout_s: Wall-clock cap on the whole map, s.
        progress: Show a progress bar on stderr.
        desc: The progress bar's label.

    Returns:
        The results, ``results[i] = fn(items[i])``.

    Raises:
        ConfigError: ``fn`` not importable by name, Ray missing or the cluster unreachable.
        TimeoutError: Tasks still running after ``timeout_s`` (they are cancelled).
    """
    check_task(fn)
    with connect(address) as ray:
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(run_unblocked)
        refs = [remote.remote(fn, x) for x in items]
        return _gather(ray, refs, timeout_s, progress, desc)


def run_unblocked(fn: Callable[[T], R], item: T) -> R:
    """``fn(item)`` with SIGINT and SIGTERM unblocked in this thread (a Ray task's wrapper).

    Ray runs a task in a thread that blocks SIGINT, and a child process inherits that mask:
    an emulator that ``flightstack sitl`` stops with SIGINT (to write its ground truth)
    never saw the signal and was killed 15 s later, without its collision count.
    """
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    return fn(item)


def _gather(ray: Any, refs: list[Any], timeout_s: float, progress: bool, desc: str) -> list[Any]:
    position = {ref: i for i, ref in enumerate(refs)}
    results: list[Any] = [None] * len(refs)
    pending = list(refs)
    deadline = time.monotonic() + timeout_s
    with tqdm(total=len(refs), desc=desc, disable=not progress, file=sys.stderr) as bar:
        while pending:
            left = deadline - time.monotonic()
            if left <= 0:
                for ref in pending:
                    ray.cancel(ref, force=True)
                raise TimeoutError(f"{len(pending)} Ray tasks still running after {timeout_s} s")
            done, pending = ray.wait(pending, num_returns=1, timeout=min(left, 60.0))
            for ref in done:
                results[position[ref]] = ray.get(ref)
            bar.update(len(done))
    return results


def cluster_cpus(address: str) -> float:
    """The CPUs the cluster at ``address`` offers in all (``ray.cluster_resources``)."""
    with connect(address) as ray:
        return float(ray.cluster_resources().get("CPU", 0.0))
