"""Interrupts that CasADi turns into errors, turned back into interrupts.

CasADi checks for signals while SUNDIALS or IPOPT run.  When Python's signal handler raises
(``KeyboardInterrupt`` for SIGINT, or the exception of a handler installed by the command
line), CasADi ends the call with a ``RuntimeError`` whose text names that exception
("rhs failed: KeyboardInterrupt").  Taken for a numerical failure, such an error would be
retried with a shorter stretch or a looser tolerance, and the run would finish with other
numbers.  :func:`reraise` raises the interrupt itself instead; every CasADi call that can
run long passes its errors through it (:func:`winchocp.numerics.captured_stderr`).
"""
from __future__ import annotations

import contextlib
import functools
import signal
import threading
from typing import Callable

#: exceptions a signal handler may raise, recognised by name in CasADi's error text
_KINDS: dict[str, type[BaseException]] = {"KeyboardInterrupt": KeyboardInterrupt}
#: (signal, the exception its handler raises) as recorded by handlers (the command line's
#: and :func:`surfaced`'s)
_SIGNALLED: list[tuple[int, type[BaseException]]] = []


def register(kind: type[BaseException]) -> None:
    """Recognise ``kind`` (raised by a signal handler) in CasADi's errors as well."""
    _KINDS[kind.__name__] = kind


def record(signum: int, kind: type[BaseException] = KeyboardInterrupt) -> None:
    """Note that signal ``signum`` arrived and that its handler raises ``kind`` (called by a
    signal handler)."""
    _SIGNALLED.append((signum, kind))


def pending() -> list[int]:
    """The signals recorded since :func:`clear`."""
    return [signum for signum, _ in _SIGNALLED]


def clear() -> None:
    _SIGNALLED.clear()


def interrupt_in(err: "BaseException | str") -> BaseException | None:
    """The interrupt behind ``err`` (a RuntimeError of CasADi's, or its text with what the
    call printed), or None."""
    text = str(err)
    for name, kind in _KINDS.items():
        if name in text:
            return kind()
    if _SIGNALLED:  # recorded, though the error does not say so (a C extension cleared it)
        return _SIGNALLED[0][1]()
    return None


def reraise(err: "BaseException | str") -> None:
    """Raise the interrupt behind ``err``, if there is one (else return)."""
    interrupt = interrupt_in(err)
    if interrupt is not None:
        raise interrupt from None


def _record_and_raise(signum, frame) -> None:
    """SIGINT while a public function runs: recorded (so that it cannot be lost in a C
    extension that clears the exception), then raised as Python's own handler does."""
    record(signum)
    raise KeyboardInterrupt()


@contextlib.contextmanager
def _watching():
    """Record SIGINT while the block runs, where Python's default handler is in place (in
    the main thread; the command line installs recording handlers of its own)."""
    install = (threading.current_thread() is threading.main_thread()
               and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    if not install:
        yield
        return
    clear()
    previous = signal.signal(signal.SIGINT, _record_and_raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        clear()  # delivered (raised) by now: no later call may see it


def surfaced(function: Callable) -> Callable:
    """Decorator of the public functions: an interrupt that arrives while they run reaches
    the caller as itself, and no result computed across one is returned.  A signal that a
    C extension swallowed is still recorded (:func:`_watching`) and raised at the end; a
    CasADi call from Python that Python reports as a ``SystemError`` ("returned a result
    with an exception set", the interrupt chained to it) is turned back into the interrupt."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with _watching():
            try:
                result = function(*args, **kwargs)
            except SystemError as err:
                chained = err.__cause__ or err.__context__
                if isinstance(chained, tuple(_KINDS.values())):
                    raise type(chained)() from None
                raise
            reraise("")  # a recorded signal: the result is not returned
            return result
    return wrapper
