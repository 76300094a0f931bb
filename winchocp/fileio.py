"""Atomic file output: write to a temporary file beside the target, then rename.

Inside :func:`output_set` the renames wait until the block ends: the files of one command
(a trajectory's CSV, JSON and PNG; every figure and table of ``reproduce``) appear together
or not at all.  A temporary file carries the id of the process that writes it
(``.NAME.winchocp-PID-XXXX.tmp``); one left behind by a process that was killed (SIGKILL
leaves no chance to clean up) is removed by the next write into that folder.
"""
from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import re
import tempfile
from pathlib import Path

#: temporary files of the innermost open output set, by target: renamed when it closes
_STAGED: contextvars.ContextVar[dict | None] = contextvars.ContextVar("winchocp_staged", default=None)


@contextlib.contextmanager
def output_set():
    """Publish the files written inside the block together, when it ends without an error.

    Each file is written to a temporary file beside its target as usual; the renames into
    place happen at the end.  On an exception (Ctrl-C included) the block's temporary files
    are removed and the targets stay as they were.  A nested block that ends well hands its
    files to the outer one.  (Should a rename itself fail, the files renamed before it stay.)
    """
    outer = _STAGED.get()
    staged: dict[Path, str] = {}
    token = _STAGED.set(staged)
    done = False
    try:
        yield
        done = True
    finally:
        _STAGED.reset(token)
        if not done:
            _discard(staged.values())
    if outer is not None:
        for path, tmp in staged.items():
            _stage(outer, path, tmp)
        return
    published = set()
    try:
        for path, tmp in staged.items():
            try:
                os.replace(tmp, path)
            except OSError as err:  # name the target, not the temporary file
                raise type(err)(err.errno, f"cannot write here: {err.strerror}", str(path)) from None
            published.add(path)
    except BaseException:
        _discard(tmp for path, tmp in staged.items() if path not in published)
        raise


def _stage(staged: dict, path: Path, tmp: str) -> None:
    """Put ``tmp`` up for ``path`` (a later write of a target replaces the earlier one)."""
    _discard([staged.pop(path)] if path in staged else [])
    staged[path] = tmp


if hasattr(os, "register_at_fork"):  # a forked worker starts outside its parent's output set
    os.register_at_fork(after_in_child=lambda: _STAGED.set(None))


def _discard(temporaries) -> None:
    for tmp in temporaries:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


_TEMPORARY = re.compile(r"^\..+\.winchocp-(\d+)-[^.]+\.tmp$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def remove_stale_temporaries(folder: "str | os.PathLike") -> list[Path]:
    """Remove the temporary files in ``folder`` whose writing process is gone; returns them."""
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            match = _TEMPORARY.match(entry.name)
            if match and int(match.group(1)) != os.getpid() and not _alive(int(match.group(1))):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
    return removed


def write_atomic(path: "str | os.PathLike", data: "str | bytes") -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    Parent folders are created.  Returns the path written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        remove_stale_temporaries(path.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.winchocp-{os.getpid()}-", suffix=".tmp", dir=path.parent)
    except OSError as err:  # name the file asked for (and its folder), not a temporary one
        raise type(err)(err.errno, f"cannot write here: {err.strerror}", str(path)) from None
    mode = "wb" if isinstance(data, bytes) else "w"
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as a plain open() would, not mkstemp's 0600
        try:
            with os.fdopen(fd, mode) as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as err:  # a full disk: name the file asked for
            raise type(err)(err.errno, f"cannot write: {err.strerror}", str(path)) from None
        staged = _STAGED.get()
        if staged is None:
            os.replace(tmp, path)
        else:  # published when the output set closes
            _stage(staged, path, tmp)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_figure(fig, path: "str | os.PathLike") -> Path:
    """Save a matplotlib figure atomically as PNG."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    return write_atomic(path, buf.getvalue())
