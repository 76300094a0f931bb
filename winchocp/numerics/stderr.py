"""CasADi's, SUNDIALS' and IPOPT's messages kept off the terminal.

The messages take two routes.  CasADi's Python bindings print through a hook that writes
to Python's ``sys.stderr`` (its warnings, such as "NLP is overconstrained", and SUNDIALS'
error messages, which CasADi's error handler passes on) and ``sys.stdout`` (IPOPT's
journal); C code that bypasses CasADi's printing writes to file descriptor 2.  The default
``sys.stderr`` writes through to fd 2, but one replaced by a Python object (Jupyter,
pytest's capture, :func:`contextlib.redirect_stderr`) does not, so neither route alone
catches everything.  While a call runs inside :func:`captured_stderr`, ``sys.stderr`` is
a buffer and fd 2 points into a temporary file.  If the call raises RuntimeError, what
was printed is appended to the error (each distinct message once, at most a few); if it
succeeds, it is dropped or, on request, written to ``sys.stderr`` afterwards.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import sys
import tempfile
import threading
from typing import Iterable

from .. import interrupts

_STAMP = re.compile(r"CasADi - \d{4}-\d\d-\d\d \d\d:\d\d:\d\d")
_STDERR_SINK = None
# fd 2 and sys.stderr are one per process: threads take turns redirecting them (CasADi's
# calls hold the GIL, so they would not run side by side anyway); a thread may nest its
# own redirections
_STDERR_LOCK = threading.RLock()
_SAVED_STDERR: int | None = None  # the real fd 2 while it is redirected (for a forked child)
_SAVED_STREAMS: dict | None = None  # the real sys.stderr (and sys.stdout) while redirected
_MESSAGES_KEPT = 5


def _new_sink_in_child() -> None:
    """A forked worker must not share the parent's sink (one file offset for all), nor
    inherit its lock held by another thread of the parent, nor its redirected streams."""
    global _STDERR_SINK, _STDERR_LOCK, _SAVED_STDERR, _SAVED_STREAMS
    _STDERR_SINK = None
    _STDERR_LOCK = threading.RLock()
    if _SAVED_STDERR is not None:  # forked while a thread had fd 2 redirected: the real one
        os.dup2(_SAVED_STDERR, 2)  # (the fd stays open: a redirection of this very thread ends with it)
        _SAVED_STDERR = None
    if _SAVED_STREAMS is not None:
        for name, stream in _SAVED_STREAMS.items():
            setattr(sys, name, stream)
        _SAVED_STREAMS = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_new_sink_in_child)


@contextlib.contextmanager
def captured_stderr(drop: Iterable[str] = (), *, replay: bool = False, stdout: bool = False,
                    source: str = "SUNDIALS"):
    """Capture what is printed to ``sys.stderr`` and to fd 2 while the block runs.

    ``drop``: lines containing any of these strings are discarded.  If the block raises
    RuntimeError, the remaining messages are appended to it as ``"{error} {source}:
    {messages}"``.  If it succeeds, they are dropped, or with ``replay`` written to
    ``sys.stderr`` after the block, line by line (empty lines left out).  ``stdout``: capture
    ``sys.stdout`` too (IPOPT's journal), in the same buffer.
    """
    global _STDERR_SINK, _SAVED_STDERR, _SAVED_STREAMS
    drop = tuple(drop)
    with _STDERR_LOCK:
        if _STDERR_SINK is None:
            _STDERR_SINK = tempfile.TemporaryFile()
        sink = _STDERR_SINK.fileno()
        start = os.lseek(sink, 0, os.SEEK_CUR)  # an enclosing capture's messages come before
        outer, outer_streams = _SAVED_STDERR, _SAVED_STREAMS
        streams = {name: getattr(sys, name) for name in (("stderr", "stdout") if stdout else ("stderr",))}
        buffer = io.StringIO()
        restored = False

        def restore() -> str:
            """fd 2 and the streams put back; returns what the block printed."""
            nonlocal restored
            if restored:
                return ""
            restored = True
            os.dup2(saved, 2)
            for name, stream in streams.items():
                setattr(sys, name, stream)
            return buffer.getvalue() + _read(sink, start)

        saved = os.dup(2)
        try:  # (a KeyboardInterrupt may come at any point: everything is undone in finally)
            _SAVED_STDERR = saved if outer is None else outer
            _SAVED_STREAMS = {**streams, **(outer_streams or {})}
            os.dup2(sink, 2)
            for name in streams:
                setattr(sys, name, buffer)
            yield
        except RuntimeError as err:
            printed = restore()
            # an interrupt that CasADi turned into an error (named in it, or in what it
            # printed: "rhs failed: KeyboardInterrupt") is no numerical failure
            interrupts.reraise(f"{err} {printed}")
            text = _summary(_kept(printed, drop))
            if text:
                raise RuntimeError(f"{err} {source}: {text}") from None
            raise
        else:
            text = restore()
            interrupts.reraise(text)  # IPOPT returns from an interrupt with a status, and a warning
            if replay:
                for line in _kept(text, drop).splitlines():
                    if line.strip():
                        print(line, file=sys.stderr)
        finally:
            restore()
            os.close(saved)
            _SAVED_STDERR, _SAVED_STREAMS = outer, outer_streams


def _read(fd: int, start: int) -> str:
    """What was written to ``fd`` from offset ``start`` on; the file is cut back to it."""
    end = os.lseek(fd, 0, os.SEEK_CUR)
    if end <= start:
        return ""
    os.lseek(fd, start, os.SEEK_SET)
    text = os.read(fd, end - start).decode(errors="replace")
    os.lseek(fd, start, os.SEEK_SET)
    os.ftruncate(fd, start)
    return text


def _kept(text: str, drop: tuple) -> str:
    """``text`` without the lines that contain one of the strings of ``drop``."""
    if not drop:
        return text
    return "\n".join(line for line in text.splitlines() if not any(part in line for part in drop))


def _summary(text: str) -> str:
    """The messages of ``text`` on one line, each distinct one once, at most a few."""
    # CasADi's warnings carry a time stamp and repeat once per failed evaluation: keep each
    # distinct message once
    parts = list(dict.fromkeys(p.strip() for p in _STAMP.split(" ".join(text.split())) if p.strip()))
    if len(parts) > _MESSAGES_KEPT:  # a failing integration can print hundreds
        parts = parts[:_MESSAGES_KEPT] + [f"(and {len(parts) - _MESSAGES_KEPT} more messages)"]
    return " ".join(parts)
