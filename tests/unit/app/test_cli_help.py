"""Every option of every command explains itself (issue 22, point 4).

Each command module (``flightstack``'s subcommands, ``python -m sim_hil`` and the
``python -m training.*`` commands) builds its parser inside ``main``; the test runs ``main``
with ``ArgumentParser.parse_args`` replaced by a trap that hands the parser back before any
work starts, then walks every option of it and of its subcommands. An option fails when it has
no help text, when it has a default the help does not state (``%(default)s``), or when it
takes a float and names no unit. Modules are found by reading the packages' sources, so a
command added later is walked too.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PACKAGES = ("flightstack", "sim_hil", "training")
# Commands the walk must reach whatever the discovery finds (it must not shrink silently).
EXPECTED = {
    "flightstack.app.cli",
    "flightstack.app.linktest",
    "training.bench_core",
    "training.demo",
    "sim_hil.__main__",
    "sim_hil.bench",
    "training.train",
    "training.evaluate",
    "training.export",
    "training.distill",
    "training.validate",
}
# A float option names its unit (m, s, Hz, ...) or says it is a rate, factor or fraction.
_UNIT = re.compile(r"\b(m|s|ms|Hz|rad|deg|cells|steps|rate|factor|fraction|ratio)\b|%")
_FLAGS = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._CountAction)


def command_modules() -> list[str]:
    """Modules of our packages with a ``main`` that adds argparse options."""
    names = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            if "def main(" in text and ".add_argument(" in text:
                names.append(".".join(path.relative_to(ROOT).with_suffix("").parts))
    return names


class _Trapped(BaseException):
    """Raised by the trap in place of parsing (a BaseException: ``except Exception`` passes)."""

    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__(parser.prog)
        self.parser = parser


def parser_of(module_name: str, monkeypatch: pytest.MonkeyPatch) -> argparse.ArgumentParser:
    """The parser ``module_name.main`` builds, taken before it parses anything."""

    def trap(self: argparse.ArgumentParser, *args: object, **kwargs: object) -> None:
        raise _Trapped(self)

    with monkeypatch.context() as patch:
        patch.setattr(argparse.ArgumentParser, "parse_args", trap)
        patch.setattr(argparse.ArgumentParser, "parse_known_args", trap)
        main = importlib.import_module(module_name).main
        try:
            main([]) if inspect.signature(main).parameters else main()
        except _Trapped as trapped:
            return trapped.parser
    raise AssertionError(f"{module_name}.main returned without parsing its arguments")


def walk(
    parser: argparse.ArgumentParser,
) -> Iterator[tuple[argparse.ArgumentParser, argparse.Action]]:
    """Every (parser, option) of ``parser`` and of its subcommands, depth first."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from walk(sub)
        else:
            yield parser, action


def has_default(action: argparse.Action) -> bool:
    """True when the option has a default worth stating (not None, empty, or a flag's off)."""
    default = action.default
    if default is None or default is argparse.SUPPRESS or action.required:
        return False
    if isinstance(action, _FLAGS):
        return False
    return not (isinstance(default, list | tuple | dict | set) and not default)


def problems(parser: argparse.ArgumentParser) -> list[str]:
    """What is missing in the help of each option of ``parser`` (empty when all is well)."""
    found = []
    for owner, action in walk(parser):
        name = f"{owner.prog} {'/'.join(action.option_strings) or action.dest}"
        text = action.help
        if not text or text is argparse.SUPPRESS:
            found.append(f"{name}: no help text")
            continue
        if has_default(action) and "%(default)" not in text:
            found.append(f"{name}: default {action.default!r} not stated (%(default)s)")
        if action.type is float and not _UNIT.search(text):
            found.append(f"{name}: a float option with no unit in {text!r}")
    return found


def test_discovery_finds_every_known_command() -> None:
    assert set(command_modules()) >= EXPECTED


@pytest.mark.parametrize("module_name", command_modules())
def test_every_option_has_help_with_unit_and_default(
    module_name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    parser = parser_of(module_name, monkeypatch)
    options = list(walk(parser))
    assert len(options) >= 2, f"{module_name}: only {len(options)} options walked"
    assert problems(parser) == []
    for owner, _ in options:  # the texts format (a stray % would raise here)
        assert owner.format_help()


def test_the_checker_catches_each_kind_of_gap() -> None:
    p = argparse.ArgumentParser(prog="demo")
    p.add_argument("--quiet", action="store_true")  # no help
    p.add_argument("--seed", type=int, default=3, help="world seed")  # default unstated
    p.add_argument("--height", type=float, help="how high")  # no unit
    p.add_argument(
        "--ok", type=float, default=1.0, help="take-off height, m (default: %(default)s)"
    )
    sub = p.add_subparsers().add_parser("run", prog="demo run")
    sub.add_argument("--out", type=Path, default=Path("x"), help="folder")  # subcommand's
    assert problems(p) == [
        "demo --quiet: no help text",
        "demo --seed: default 3 not stated (%(default)s)",
        "demo --height: a float option with no unit in 'how high'",
        "demo run --out: default PosixPath('x') not stated (%(default)s)",
    ]
