"""What every fuzz target shares: the ``Target`` record, the input ``Reader``, byte edits.

A ``Target`` builds its decoder once (``setup``), then ``run`` feeds it one generated input;
it may raise only the decoder's documented error types (``allowed``). ``SwallowedError`` and
``reraise`` turn an exception that a decoder's per-message boundary caught into a crash.
Every target draws one hypothesis byte string (``fuzz_bytes``), which a ``Reader`` turns into
structure; ``mutate`` applies byte edits (flip, delete, insert, truncate).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from flightstack.core.errors import FlightstackError

Setup = Callable[[Path], Any]
Run = Callable[[Any, Any], None]


@dataclass
class Target:
    """One decoder under fuzz.

    Attributes:
        name: What ``--decoder`` calls it.
        what: The decoder, in words (module / entry point).
        setup: Builds the decoder's state once, given a scratch folder.
        strategy: hypothesis strategy of one input.
        run: Feeds one input to the decoder.
        allowed: Exception types the decoder documents for bad input.
        time_limit_s: Per-input limit; a longer input is a hang.
    """

    name: str
    what: str
    setup: Setup
    strategy: st.SearchStrategy[Any]
    run: Run
    allowed: tuple[type[BaseException], ...] = (FlightstackError,)
    time_limit_s: float = 2.0
    teardown: Callable[[Any], None] = field(default=lambda state: None)


class SwallowedError(Exception):
    """A decoder's per-message boundary caught this (a bug it survived, still a crash)."""


def reraise(_key: str, what: str, exc: BaseException) -> None:
    """A per-message error boundary's ``report`` that raises what it caught, as a crash."""
    raise SwallowedError(f"{what}: {type(exc).__name__}: {exc}") from exc


def mutate(data: bytes, ops: list[tuple[int, int, int]]) -> bytes:
    """Apply (kind, position, value) edits: flip a byte, delete one, insert one, truncate."""
    buf = bytearray(data)
    for kind, pos, value in ops:
        if not buf:
            buf.append(value & 0xFF)
            continue
        i = pos % len(buf)
        if kind == 0:
            buf[i] ^= value & 0xFF or 0x01
        elif kind == 1:
            del buf[i]
        elif kind == 2:
            buf.insert(i, value & 0xFF)
        else:
            del buf[i:]
    return bytes(buf)


class Reader:
    """Structure drawn from one hypothesis byte string (cheap: one draw per input).

    hypothesis' byte strings favour zeros, repeats and boundary values, and each decision
    below consumes a byte or a few, so a short string makes a simple input. Past the end every
    read gives zeros.
    """

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._at = 0

    def take(self, n: int) -> bytes:
        """The next ``n`` bytes (zero-padded past the end)."""
        out = self._data[self._at : self._at + n]
        self._at += n
        return out + bytes(n - len(out))

    def u8(self) -> int:
        """One byte."""
        return self.take(1)[0]

    def uint(self, n: int) -> int:
        """An ``n``-byte little-endian unsigned integer."""
        return int.from_bytes(self.take(n), "little")

    def pick(self, options: Any) -> Any:
        """One of ``options``."""
        return options[self.u8() % len(options)]

    def chunk(self, limit: int) -> bytes:
        """A byte string of up to ``limit`` bytes (its length is the next byte)."""
        return self.take(self.u8() % (limit + 1))

    def rest(self) -> bytes:
        """Whatever is left."""
        out = self._data[self._at :]
        self._at = len(self._data)
        return out

    def edits(self, count: int) -> list[tuple[int, int, int]]:
        """Up to ``count`` byte edits for ``mutate``."""
        return [(self.u8() % 4, self.uint(3), self.u8()) for _ in range(self.u8() % (count + 1))]

    def number(self) -> float | int:
        """A TOML number: an edge value, a small integer, a big one, or any double."""
        kind = self.u8() % 6
        if kind == 0:
            return self.pick([0, 1, -1, 0.5, 1e9, -1e-9, math.nan, math.inf, -math.inf, 1e308])
        if kind == 1:
            return self.u8() - 64
        if kind == 2:
            return int.from_bytes(self.take(8), "little", signed=True)
        if kind == 3:
            return self.u8() / 8.0
        value = struct.unpack("<d", self.take(8))[0]
        return 0.0 if math.isnan(value) and kind == 5 else value

    def value(self, depth: int = 0) -> Any:
        """Any TOML value (numbers most often)."""
        kind = self.u8() % 8
        if kind < 4:
            return self.number()
        if kind == 4:
            return bool(self.u8() & 1)
        if kind == 5:
            return self.chunk(12).decode("utf-8", errors="replace")
        if depth < 2:
            return [self.value(depth + 1) for _ in range(self.u8() % 4)]
        return self.number()


def fuzz_bytes(max_size: int) -> st.SearchStrategy[bytes]:
    """The one strategy every target draws from."""
    return st.binary(max_size=max_size)
