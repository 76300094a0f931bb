"""The folder of finished chunks of an outcome map (``outcome_map(..., checkpoint=DIR)``):
what lets an interrupted map be finished (``winchocp map --resume``).

The folder holds ``manifest.json`` (the grid and every setting that changes a cell: case,
axes, parameters, options, method, tolerances, t_end, chunk size, outcome labels), one
``chunk-NNNNNN.json`` per finished chunk (its cells' outcome codes, times to wind and
messages) and, once computed, ``threshold.json`` (the threshold curve).  Each file is
written atomically as soon as it is complete, also inside an enclosing
:func:`~winchocp.fileio.output_set` (whose files appear only when it ends): a chunk that is
done stays done whatever happens next.  The manifest is written with the first chunk, so an
interruption before any chunk is finished leaves no folder.  A folder whose manifest
differs from the map asked for is refused by name, its files left as they are; a chunk
file that cannot be read, or does not fit its place in the grid, is simulated again.
"""
from __future__ import annotations

import contextvars
import json
import math
import os
from pathlib import Path
from typing import Any

from ..checks import shown
from ..errors import ParameterError
from ..fileio import write_atomic

MANIFEST = "manifest.json"
CURVE = "threshold.json"
#: the kind and version of the folder's files, the first entry of the manifest
FORMAT = "winchocp outcome map chunks 1"


def _publish(path: Path, data: dict) -> None:
    """Write ``data`` as JSON to ``path`` at once: in a fresh context, where no enclosing
    output set holds the file back until it ends (or discards it on an error)."""
    contextvars.Context().run(write_atomic, path, json.dumps(data) + "\n")


def _read(path: Path) -> Any:
    """The JSON in ``path``, or None where it is missing or cannot be read."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _finite(values: list) -> list:
    """Floats as JSON values (NaN as null)."""
    return [v if math.isfinite(v) else None for v in map(float, values)]


def _floats(values: list) -> list[float]:
    return [math.nan if v is None else float(v) for v in values]


class Checkpoint:
    """The chunks of one map in ``folder`` (see the module doc); built by :meth:`open`."""

    def __init__(self, folder: Path, manifest: dict):
        self.folder = folder
        self.manifest = manifest
        self._started = (folder / MANIFEST).exists()

    @classmethod
    def open(cls, folder: "str | os.PathLike", manifest: dict) -> "Checkpoint":
        """The checkpoint in ``folder`` for the map described by ``manifest`` (JSON values);
        ParameterError (named ``checkpoint``) if the folder holds the chunks of another map
        or is no folder."""
        if not isinstance(folder, (str, os.PathLike)):
            raise ParameterError("checkpoint", f"{type(folder).__name__} is not a folder path",
                                 "a path (str or pathlib.Path) or None")
        folder = Path(folder)
        manifest = json.loads(json.dumps({"format": FORMAT, **manifest}))  # as it reads back
        if folder.exists() and not folder.is_dir():
            raise ParameterError("checkpoint", f"{folder} is a file, not a folder", "a folder (created if missing)")
        path = folder / MANIFEST
        if path.exists():
            old = _read(path)
            if not isinstance(old, dict):
                raise ParameterError("checkpoint", f"{path} cannot be read as the manifest of a map",
                                     "a folder written by outcome_map, or a new one")
            _check_same(folder, old, manifest)
        return cls(folder, manifest)

    def _chunk_path(self, k: int) -> Path:
        return self.folder / f"chunk-{k:06d}.json"

    def chunk(self, k: int, size: int) -> tuple[list, list, list] | None:
        """(outcome codes, times to wind, messages) of chunk ``k`` of ``size`` cells, or None
        where it is not finished (or its file does not fit)."""
        if not self._started:
            return None
        data = _read(self._chunk_path(k))
        try:
            codes, t_wind, messages = data["outcome"], _floats(data["t_wind"]), data["messages"]
            n_labels = len(self.manifest["labels"])
            fits = (data["chunk"] == k and len(codes) == len(t_wind) == len(messages) == size
                    and all(isinstance(c, int) and 0 <= c < n_labels for c in codes)
                    and all(isinstance(m, str) for m in messages))
        except (TypeError, KeyError, ValueError):
            return None
        return (codes, t_wind, messages) if fits else None

    def save_chunk(self, k: int, codes: list, t_wind: list, messages: list) -> None:
        """Keep chunk ``k`` (and, with the first chunk, the manifest)."""
        if not self._started:
            _publish(self.folder / MANIFEST, self.manifest)
            self._started = True
        _publish(self._chunk_path(k), {"chunk": k, "outcome": [int(c) for c in codes],
                                       "t_wind": _finite(t_wind), "messages": list(messages)})

    def curve(self, size: int) -> dict | None:
        """The threshold curve kept for ``size`` values, or None."""
        data = _read(self.folder / CURVE) if self._started else None
        try:
            curve = {"param": data["param"], "values": _floats(data["values"]),
                     "threshold": _floats(data["threshold"]), "error": list(data["error"])}
            fits = len(curve["values"]) == len(curve["threshold"]) == len(curve["error"]) == size
        except (TypeError, KeyError, ValueError):
            return None
        return curve if fits else None

    def save_curve(self, curve: dict) -> None:
        """Keep the threshold curve (once a chunk is kept: the manifest is there)."""
        if self._started:
            _publish(self.folder / CURVE, {"param": curve["param"], "values": _finite(curve["values"]),
                                           "threshold": _finite(curve["threshold"]),
                                           "error": list(curve["error"])})


def _check_same(folder: Path, old: dict, new: dict) -> None:
    """ParameterError naming every setting in which the kept map ``old`` differs from the
    map asked for, ``new``."""
    if old.get("format") != new["format"]:
        raise ParameterError("checkpoint", f"{folder} holds files of another kind or version "
                             f"({shown(old.get('format'))})", "a folder written by this outcome_map, or a new one")
    diffs = []
    for key, value in new.items():
        was = old.get(key)
        if was == value:
            continue
        if isinstance(value, dict) and isinstance(was, dict):
            names = sorted(set(value) | set(was), key=str)
            diffs += [f"{name} = {shown(was.get(name))} there, {shown(value.get(name))} here"
                      for name in names if was.get(name) != value.get(name)]
        else:
            diffs.append(f"{key} = {shown(was)} there, {shown(value)} here")
    if diffs:
        raise ParameterError("checkpoint", f"the partial map in {folder} was made with other settings: "
                             + "; ".join(diffs), "the settings it was made with, or remove the folder to start again")
