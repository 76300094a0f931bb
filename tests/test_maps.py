"""Outcome maps (``winchocp.outcome_map``, ``winchocp map``): each cell's outcome and time to
wind against independent facts, the boundary of the fully wound cells on the threshold curve,
bad input refused by name before any run, the files written, and an interrupted map finished
with the chunks it kept.

References: case 1 from rest at x0 = 0 does not move up unless M > m g r (the static
gravity torque), pays out at once below it, and above it winds by the closed-form time of
``tests/reference.py`` (``case1_wound_time``).  The threshold torque M*(p) separates the
cells that wind from those that do not: the simulation of the cells and the threshold
solver meet on the curve.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import winchocp as wc
from winchocp import ParameterError
from winchocp.cli import main
from winchocp.studies import maps as maps_module

from reference import case1_wound_time

COMMAND = [sys.executable, "-m", "winchocp"]
EX1 = ("ex1", ("M", 40.0, 60.0, 6), ("Mb", 5.0, 20.0, 5))  # M on the x axis
EX3 = ("ex3", ("gr", 0.005, 0.06, 6), ("M", 45.0, 65.0, 9))  # M on the y axis


@pytest.fixture(scope="module")
def ex1_map():
    return wc.outcome_map(*EX1)


@pytest.fixture(scope="module")
def ex3_map():
    return wc.outcome_map(*EX3)


# -- the cells against independent facts --------------------------------------------------------
def test_case1_cells_wind_above_m_g_r_by_the_closed_form_time_and_pay_out_below(ex1_map):
    res = ex1_map
    m, g, r, l = 20.0, 9.81, 0.25, 20.0
    assert res.shape == (5, 6) and res.labels[:2] == ("fully_wound", "rope_unwound")
    labels = res.cell_labels()
    for iy, Mb in enumerate(res.y):
        for ix, M in enumerate(res.x):
            if M > m * g * r:
                assert labels[iy, ix] == "fully_wound"
                T = case1_wound_time(M=M, Mb=Mb, m=m, g=g, r=r, l=l)
                assert abs(res.t_wind[iy, ix] - T) < 1e-7 * T
            else:
                assert labels[iy, ix] == "rope_unwound" and math.isnan(res.t_wind[iy, ix])
                assert "at t = 0 s" in res.messages[iy, ix]  # x0 = 0: paid out at once
    assert res.counts == {"fully_wound": 15, "rope_unwound": 15, "slack": 0, "stalled": 0, "failed": 0}
    assert res.success and res.status == "complete"


def test_a_curve_along_the_other_axis_is_the_threshold(ex1_map, ex3_map):
    curve = ex1_map.threshold
    assert curve["param"] == "Mb" and np.array_equal(curve["values"], ex1_map.y)
    assert np.allclose(curve["threshold"], 20.0 * 9.81 * 0.25, rtol=1e-12, atol=0)  # static: m g r
    curve = ex3_map.threshold
    assert curve["param"] == "gr"
    for gr, M in zip(curve["values"][::5], curve["threshold"][::5]):
        assert abs(M - wc.threshold("ex3", {"gr": gr}).threshold) < 1e-8 * M


def test_the_fully_wound_boundary_lies_on_the_threshold_curve(ex3_map):
    res = ex3_map
    dM = res.y[1] - res.y[0]
    wound = res.outcome == res.labels.index("fully_wound")
    assert 0 < wound.sum() < wound.size
    for ix in range(res.x.size):
        M_star = res.threshold["threshold"][ix]
        assert np.all(res.y[wound[:, ix]] > M_star)  # nothing winds below M*
        assert np.all(wound[res.y >= M_star + dM, ix])  # everything a grid step above M* does
        assert np.all(np.isnan(res.t_wind[~wound[:, ix], ix]))
    # below M* a thin rope pays out at once; a thick one stalls at first (radius grows)
    assert res.counts["stalled"] > 0 and res.counts["rope_unwound"] > 0


def test_the_outcomes_are_read_from_the_model_and_the_result_is_frozen(ex1_map):
    res = ex1_map
    terminal = [e.name for e in wc.get_model("ex1").dae({}).events if e.action == "terminal"]
    assert res.labels == (*terminal, "stalled", "failed")
    assert res.statuses == (*terminal, "t_end", "failed")
    with pytest.raises(ValueError):
        res.outcome[0, 0] = 1
    with pytest.raises(ValueError):
        res.t_wind.flags.writeable = True
    with pytest.raises(TypeError):
        res.counts["failed"] = 1
    assert "\n" not in repr(res) and "6 x 5 cells of M x Mb" in repr(res)
    data = json.loads(res.to_json())
    assert data["outcome"] == res.outcome.tolist() and data["labels"] == list(res.labels)
    assert data["threshold"]["param"] == "Mb" and len(data["messages"]) == 5


def test_without_a_torque_axis_there_is_no_curve():
    res = wc.outcome_map("ex1", ("Mb", 5.0, 20.0, 2), ("r", 0.2, 0.3, 2), {"M": 60.0})
    assert res.threshold is None and res.note == ""
    res = wc.outcome_map("ex1", ("M", 55.0, 60.0, 2), ("v0", 0.0, 1.0, 2))
    assert res.threshold is None and "v0" in res.note  # no threshold problem along v0
    assert res.counts["fully_wound"] == 4


# -- bad input, by name, before any run -------------------------------------------------------------
BAD = {  # (x, y, params) -> the name the error carries
    "unknown parameter": (("Mbb", 5, 20, 5), ("M", 40, 60, 6), None, "x"),
    "option as an axis": (("M", 40, 60, 6), ("differentiate_inertia", 0, 1, 2), None, "y"),
    "N < 2": (("M", 40, 60, 1), ("Mb", 5, 20, 5), None, "x"),
    "LO >= HI": (("M", 40, 60, 6), ("Mb", 20, 5, 5), None, "y"),
    "LO = HI": (("M", 40, 40, 6), ("Mb", 5, 20, 5), None, "x"),
    "outside the valid range": (("M", 40, 60, 6), ("Mb", -1, 20, 5), None, "y"),
    "the same name twice": (("M", 40, 60, 6), ("M", 45, 50, 5), None, "y"),
    "too many cells": (("M", 40, 60, 1001), ("Mb", 5, 20, 1000), None, "grid"),
    "an axis also set": (("M", 40, 60, 6), ("Mb", 5, 20, 5), {"Mb": 3}, "params"),
    "a cell outside the rope": (("M", 40, 60, 6), ("x0", 0, 25, 5), None, "y"),
}


@pytest.mark.parametrize("bad", list(BAD))
def test_bad_input_is_refused_by_name_before_any_run(bad, tmp_path, monkeypatch):
    x, y, params, name = BAD[bad]
    runs = []
    monkeypatch.setattr(maps_module, "simulate_many", lambda case, sets, **kw: runs.append(len(sets)) or [])
    with pytest.raises(ParameterError) as info:
        wc.outcome_map("ex1", x, y, params, checkpoint=tmp_path / "cp")
    assert info.value.name == name and info.value.allowed
    assert sum(runs) == 0 and not (tmp_path / "cp").exists()
    if bad == "too many cells":
        assert "1,001,000 cells" in str(info.value) and "1,000,000" in str(info.value)
    if bad == "unknown parameter":
        assert "did you mean 'Mb'" in str(info.value)


def _axis(spec) -> str:
    return f"{spec[0]}={spec[1]}:{spec[2]}:{spec[3]}"


def run_cli(capsys, *argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("bad", list(BAD))
def test_bad_input_on_the_command_line_is_one_line_exit_2_and_no_file(bad, tmp_path, capsys):
    x, y, params, name = BAD[bad]
    sets = [f"--set={k}={v}" for k, v in (params or {}).items()]
    out = tmp_path / "out"
    rc, stdout, err = run_cli(capsys, "map", "ex1", "--x", _axis(x), "--y", _axis(y), *sets, "--out", out)
    flag = {"x": "--x", "y": "--y", "grid": "--x/--y", "params": "--set"}[name]
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"winchocp: error: {flag}: ")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, flag", [
    (["--x", "M=40:60"], "--x"), (["--x", "M40:60:6"], "--x"), (["--x", "M=a:60:6"], "--x"),
    (["--y", "Mb=5:20:2.5"], "--y"), (["--rtol", "5"], "--rtol"), (["--t-end", "-1"], "--t-end"),
    (["--method", "rk4"], "--method"), (["--chunk-size", "0"], "--chunk-size"),
])
def test_bad_flags_are_named(argv, flag, tmp_path, capsys):
    args = {"--x": "M=40:60:6", "--y": "Mb=5:20:5"}
    args.update(dict(zip(argv[::2], argv[1::2])))
    rc, _, err = run_cli(capsys, "map", "ex1", *[t for kv in args.items() for t in kv], "--out", tmp_path / "o")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and f": error: {flag}: " in err, err
    assert list(tmp_path.iterdir()) == []


# -- the files of the command ---------------------------------------------------------------------------
def test_the_command_writes_the_png_csv_and_json_of_every_cell(ex3_map, tmp_path, capsys):
    import matplotlib.pyplot as plt

    case, x, y = EX3
    out = tmp_path / "out"
    figures = set(plt.get_fignums())
    rc, stdout, err = run_cli(capsys, "map", case, "--x", _axis(x), "--y", _axis(y), "--out", out)
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["map.csv", "map.json", "map.png"]
    assert "6 x 9 cells" in stdout and "54/54 cells, threshold curve 6/6" in err
    assert set(plt.get_fignums()) == figures  # the figure is closed
    rows = list(csv.reader(io.StringIO((out / "map.csv").read_text())))
    assert rows[0] == ["gr", "M", "outcome", "t_wind", "status", "message"] and len(rows) == 55
    for row, cell in zip(rows[1:], ex3_map.cells()):
        assert float(row[0]) == cell[0] and float(row[1]) == cell[1] and row[2] == cell[2]
        assert (row[3] == "") if math.isnan(cell[3]) else float(row[3]) == cell[3]
        assert row[4:] == list(cell[4:])
    assert {(r[2], r[4]) for r in rows[1:]} == {("fully_wound", "fully_wound"), ("rope_unwound", "rope_unwound"),
                                                ("stalled", "t_end")}
    data = json.loads((out / "map.json").read_text())
    assert {k: v for k, v in data.items() if k != "elapsed"} == \
        {k: v for k, v in ex3_map.to_dict().items() if k != "elapsed"}
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# -- interrupted maps and --resume ------------------------------------------------------------------------
def test_an_interrupted_map_resumes_with_the_missing_chunks_only(tmp_path, monkeypatch):
    # the same chunks as the interrupted map: a run's last digits may depend on the batch it
    # is simulated in (events within ~1e-8 s)
    uninterrupted = wc.outcome_map(*EX1, chunk_size=10)
    runs = []
    simulate_many = maps_module.simulate_many

    def counted(case, sets, **kw):
        runs.append(len(sets))
        return simulate_many(case, sets, **kw)

    def stop_after_first_chunk(done, total):
        if done >= 10:
            raise KeyboardInterrupt

    monkeypatch.setattr(maps_module, "simulate_many", counted)
    cp = tmp_path / "cp"
    with pytest.raises(KeyboardInterrupt):
        wc.outcome_map(*EX1, checkpoint=cp, chunk_size=10, progress=stop_after_first_chunk)
    assert sorted(p.name for p in cp.iterdir()) == ["chunk-000000.json", "manifest.json"]
    runs.clear()
    res = wc.outcome_map(*EX1, checkpoint=cp, chunk_size=10)
    assert sum(runs) == 20  # the two chunks that were missing
    assert np.array_equal(res.outcome, uninterrupted.outcome) and (res.messages == uninterrupted.messages).all()
    assert np.array_equal(res.t_wind, uninterrupted.t_wind, equal_nan=True)
    assert res.to_dict()["threshold"] == uninterrupted.to_dict()["threshold"]
    runs.clear()
    again = wc.outcome_map(*EX1, checkpoint=cp, chunk_size=10)  # every chunk and the curve kept
    assert sum(runs) == 0 and again.to_dict() | {"elapsed": 0} == res.to_dict() | {"elapsed": 0}
    with pytest.raises(ParameterError) as info:  # another grid: refused by name, files kept
        wc.outcome_map(EX1[0], EX1[1], ("Mb", 5.0, 21.0, 5), checkpoint=cp, chunk_size=10)
    assert info.value.name == "checkpoint" and "y = ['Mb', 5.0, 20.0, 5] there" in str(info.value)
    with pytest.raises(ParameterError, match="m = 20.0 there, 21.0 here"):
        wc.outcome_map(*EX1, {"m": 21.0}, checkpoint=cp, chunk_size=10)
    assert len(list(cp.iterdir())) == 5


def test_an_unfinished_map_is_not_overwritten_without_resume(tmp_path, capsys):
    case, x, y = EX1
    partial = tmp_path / ".map-partial"
    partial.mkdir()
    rc, _, err = run_cli(capsys, "map", case, "--x", _axis(x), "--y", _axis(y), "--out", tmp_path)
    assert rc == 2 and err.startswith("winchocp: error: --resume: ") and list(tmp_path.iterdir()) == [partial]


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONHASHSEED="0", PYTHONUNBUFFERED="1")
    env.pop("WINCHOCP_DEBUG", None)
    return subprocess.Popen(COMMAND + args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def test_a_sigint_keeps_the_finished_chunks_and_resume_completes_the_map(tmp_path):
    out = tmp_path / "out"
    argv = ["map", "ex1", "--x", "M=40:80:15", "--y", "Mb=5:20:12", "--chunk-size", "12", "--rtol", "1e-8",
            "--out", str(out)]
    proc = _start(argv, tmp_path)
    first = out / ".map-partial" / "chunk-000000.json"
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "winchocp: interrupted" and "Traceback" not in err
    assert [p.name for p in out.iterdir()] == [".map-partial"]
    kept = sorted(p.name for p in (out / ".map-partial").iterdir())
    chunks = [k for k in kept if k.startswith("chunk-")]
    assert "manifest.json" in kept and 1 <= len(chunks) <= 15 and not any(".tmp" in k for k in kept)
    done = subprocess.run(COMMAND + argv + ["--resume"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["map.csv", "map.json", "map.png"]
    data = json.loads((out / "map.json").read_text())
    assert sum(data["counts"].values()) == 180 and data["status"] == "complete"
    M = np.array(data["x"])
    wound = np.array(data["outcome"]) == data["labels"].index("fully_wound")
    assert np.all(wound == (M > 20.0 * 9.81 * 0.25)[None, :])  # case 1 from rest: M > m g r
