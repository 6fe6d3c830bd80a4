"""``flightstack --version``: the installed package's version and, in a checkout, its git revision.

The version comes from the package metadata (``pyproject.toml`` via ``importlib.metadata``).
The revision is asked of git only when ``--version`` is given and only when the package sits
in a git checkout, so building the parser costs nothing and an installed wheel never runs git.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, Final

DISTRIBUTION: Final[str] = "forest-explorer"
"""The project's distribution name (``[project] name`` in ``pyproject.toml``)."""
_GIT_TIMEOUT_S: Final[float] = 2.0


def package_version() -> str:
    """The installed distribution's version, or ``unknown`` when it is not installed."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def git_revision(root: Path | None = None) -> str | None:
    """``git describe --always --dirty`` of the checkout holding the package, or None.

    Args:
        root: The checkout's top folder; by default the one above the ``flightstack`` package.

    Returns:
        For example ``a2d0941c3e1f`` or ``a2d0941c3e1f-dirty``; None outside a git checkout, or
        when git is missing or slow (more than 2 s).
    """
    top = root if root is not None else Path(__file__).resolve().parents[2]
    if not (top / ".git").exists():  # a folder in a clone, a file in a worktree
        return None
    cmd = ["git", "-C", str(top), "describe", "--always", "--dirty", "--abbrev=12"]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=_GIT_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired):
        return None
    revision = done.stdout.strip()
    return revision if done.returncode == 0 and revision else None


def version_text() -> str:
    """``flightstack VERSION`` plus ``(git REVISION)`` when there is one."""
    revision = git_revision()
    return f"flightstack {package_version()}" + (f" (git {revision})" if revision else "")


class VersionAction(argparse.Action):
    """``--version``: print ``version_text()`` and exit 0 (git is asked only then)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        kwargs.setdefault("help", "print the package version and git revision, then exit")
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: object,
        option_string: str | None = None,
    ) -> None:
        """Print the version and leave."""
        sys.stdout.write(version_text() + "\n")
        parser.exit()
