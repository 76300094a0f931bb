"""SUNDIALS' and CasADi's C-level messages kept off the terminal.

CasADi's integrators print through the C library to file descriptor 2.  While a call runs
inside :func:`captured_stderr`, fd 2 points into a temporary file; if the call raises, what
was printed is appended to the error (each distinct message once, at most a few), and if it
succeeds, it is dropped.
"""
from __future__ import annotations

import contextlib
import os
import re
import tempfile
import threading

_STAMP = re.compile(r"CasADi - \d{4}-\d\d-\d\d \d\d:\d\d:\d\d")
_STDERR_SINK = None
# fd 2 is one per process: threads take turns redirecting it (CasADi's calls hold the GIL,
# so they would not run side by side anyway); a thread may nest its own redirections
_STDERR_LOCK = threading.RLock()
_SAVED_STDERR: int | None = None  # the real fd 2 while it is redirected (for a forked child)
_MESSAGES_KEPT = 5


def _new_sink_in_child() -> None:
    """A forked worker must not share the parent's sink (one file offset for all), nor
    inherit its lock held by another thread of the parent."""
    global _STDERR_SINK, _STDERR_LOCK, _SAVED_STDERR
    _STDERR_SINK = None
    _STDERR_LOCK = threading.RLock()
    if _SAVED_STDERR is not None:  # forked while a thread had fd 2 redirected: the real one
        os.dup2(_SAVED_STDERR, 2)  # (the fd stays open: a redirection of this very thread ends with it)
        _SAVED_STDERR = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_new_sink_in_child)


@contextlib.contextmanager
def captured_stderr():
    """Keep SUNDIALS' C-level messages off the terminal; on failure, add them to the error."""
    global _STDERR_SINK, _SAVED_STDERR
    with _STDERR_LOCK:
        if _STDERR_SINK is None:
            _STDERR_SINK = tempfile.TemporaryFile()
        sink = _STDERR_SINK.fileno()
        saved = os.dup(2)
        outer, _SAVED_STDERR = _SAVED_STDERR, (saved if _SAVED_STDERR is None else _SAVED_STDERR)
        os.dup2(sink, 2)
        try:
            yield
        except RuntimeError as err:
            os.dup2(saved, 2)
            text = _drain(sink)
            if text:
                raise RuntimeError(f"{err} SUNDIALS: {text}") from None
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            _SAVED_STDERR = outer
            if os.lseek(sink, 0, os.SEEK_CUR):  # messages of a call that succeeded: dropped
                _drain(sink)


def _drain(fd: int) -> str:
    size = os.lseek(fd, 0, os.SEEK_CUR)
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, size).decode(errors="replace") if size else ""
    os.lseek(fd, 0, os.SEEK_SET)
    os.ftruncate(fd, 0)
    # CasADi's warnings carry a time stamp and repeat once per failed evaluation: keep each
    # distinct message once
    parts = list(dict.fromkeys(p.strip() for p in _STAMP.split(" ".join(text.split())) if p.strip()))
    if len(parts) > _MESSAGES_KEPT:  # a failing integration can print hundreds
        parts = parts[:_MESSAGES_KEPT] + [f"(and {len(parts) - _MESSAGES_KEPT} more messages)"]
    return " ".join(parts)
