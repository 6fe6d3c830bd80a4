"""The command lines name the fix for common mistakes in one line (issue 22, point 4)."""

from __future__ import annotations

import argparse
import errno
import re
import socket
from pathlib import Path

import pytest

from flightstack.app import about, cli
from flightstack.core.errors import ConfigError, TransportError
from flightstack.core.hints import PORT_IN_USE, link_kind, os_error_hint, require_model, with_hint


def test_version_prints_the_package_version_and_exits_0(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out.strip()
    assert re.fullmatch(r"flightstack \d+\.\d+\.\S+( \(git [0-9a-f]{7,}(-dirty)?\))?", out), out
    assert out.startswith(f"flightstack {about.package_version()}")


def test_git_revision_is_none_outside_a_checkout(tmp_path: Path) -> None:
    assert about.git_revision(tmp_path) is None


@pytest.mark.parametrize(
    ("value", "fix"),
    [
        ("udp://127.0.0.1:14550", "--link mavlink or --link crazyflie"),
        ("radio://0/80/2M", "--link mavlink or --link crazyflie"),
        ("mavlink:udpin:0.0.0.0:14550", "--link mavlink)"),
        ("crazyflie:radio://0/80/2M", "--link crazyflie)"),
    ],
)
def test_sitl_link_given_a_uri_names_the_kind_to_give(value: str, fix: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=re.escape(fix)):
        link_kind(value)


def test_sitl_link_passes_kinds_through() -> None:
    assert link_kind("mavlink") == "mavlink"
    assert link_kind("bogus") == "bogus"  # argparse's choices reports it


def test_a_usage_error_is_one_line_with_the_fix(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        cli.main(["sitl", "--link", "radio://0/80/2M"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "sitl takes the link kind" in err
    assert "(see flightstack sitl --help)" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["sitl", "--model", "MISSING"],
        ["bench-mission", "--model", "MISSING"],
        ["replay", "LOG", "--model", "MISSING"],
    ],
)
def test_a_missing_model_stops_before_anything_starts(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.onnx"
    argv = [str(missing) if a == "MISSING" else str(tmp_path / "f.mcap") if a == "LOG" else a
            for a in argv]  # fmt: skip
    assert cli.main([*argv, "--out", str(tmp_path / "run")] if argv[0] == "sitl" else argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"--model {missing}: no such file" in err
    assert "python -m training.export" in err
    assert not (tmp_path / "run").exists()


def test_require_model_passes_an_existing_file(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    model.write_bytes(b"x")
    assert require_model(model) == model
    with pytest.raises(ConfigError, match="--selector NAME"):
        require_model(tmp_path / "other.onnx", instead="--selector NAME")


def _port_in_use_error() -> OSError:
    """A real bind on a port another socket holds."""
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as late,
    ):
        held.bind(("127.0.0.1", 0))
        try:
            late.bind(held.getsockname())
        except OSError as e:
            return e
    raise AssertionError("a second bind on a held UDP port succeeded")


def test_a_port_in_use_is_recognised_through_the_bridges_wrapping() -> None:
    cause = _port_in_use_error()
    assert cause.errno == errno.EADDRINUSE
    wrapped = TransportError("cannot open mavlink:udpin:127.0.0.1:14550")
    wrapped.__cause__ = cause  # as ``raise ... from e`` in the bridges
    assert os_error_hint(wrapped) == PORT_IN_USE
    assert with_hint("link down", wrapped) == f"link down: {PORT_IN_USE}"
    assert os_error_hint(OSError(errno.ENOENT, "no file")) is None
    assert with_hint("x", ValueError("y")) == "x"


def test_fly_with_a_missing_model_stops_before_connecting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "flight.toml"
    missing = tmp_path / "nowhere.onnx"
    config.write_text(f'[link]\nuri = "fake:"\n[mission.selection]\nmodel_path = "{missing}"\n')
    assert cli.main(["fly", "--config", str(config), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"[mission.selection] model_path {missing}: no such file" in err
    assert not (tmp_path / "run").exists()
