"""A Ctrl-C is an operator interrupt however it reaches the tick loop."""

from __future__ import annotations

from flightstack.mission.runner import is_interrupt


def _wrapped(inner: BaseException) -> SystemError:
    try:
        try:
            raise inner
        except BaseException as e:
            raise SystemError("CPUDispatcher(<f>) returned a result with an exception set") from e
    except SystemError as outer:
        return outer


def test_an_interrupt_wrapped_by_a_compiled_function_is_still_an_interrupt() -> None:
    assert is_interrupt(KeyboardInterrupt())
    assert is_interrupt(_wrapped(KeyboardInterrupt("signal 2")))


def test_other_errors_are_not_interrupts() -> None:
    assert not is_interrupt(SystemError("returned a result with an exception set"))
    assert not is_interrupt(_wrapped(ValueError("bad")))
    loop = RuntimeError("a")
    loop.__context__ = RuntimeError("b")
    loop.__context__.__context__ = loop  # a cycle ends the walk
    assert not is_interrupt(loop)
