"""The command line: JSON schema, --set, --out, --plot, cases, bad input, atomic writes, reproduce.

Most runs call ``winchocp.cli.main`` in-process (capsys); two go through ``python -m winchocp``
in a subprocess to check the real entry point, exit codes and the absence of tracebacks.
"""
from __future__ import annotations

import importlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import winchocp
from winchocp import fileio, get_model, simulate
from winchocp.cli import main, parse_sets
from winchocp.results.trajectory import CSV_COLUMNS

ROOT = Path(__file__).resolve().parent.parent
CASES_DIR = ROOT / "cases"
REPORT_FIELDS = {"case", "params", "options", "method", "status", "message", "t_final", "t_final_error",
                 "final", "events", "max_alg_residual", "energy_balance_error"}


def run(capsys, *argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse errors exit through the parser
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def run_subprocess(*argv):
    return subprocess.run([sys.executable, "-m", "winchocp", *map(str, argv)], capture_output=True,
                          text=True, cwd=ROOT, timeout=120,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})


def strict_json(text):
    def no_constant(c):
        raise ValueError(f"non-standard JSON constant {c}")
    return json.loads(text, parse_constant=no_constant)


# -- simulate --json ------------------------------------------------------------------------
@pytest.mark.parametrize("case, method", [("ex1", "idas"), ("ex2", "cvodes"), ("ex3", "idas"),
                                          ("ex4", "cvodes")])
def test_simulate_json_schema(capsys, case, method):
    rc, out, err = run(capsys, "simulate", case, "--method", method, "--json")
    assert rc == 0, err
    rep = strict_json(out)  # the whole of stdout is one JSON object
    assert isinstance(rep, dict) and REPORT_FIELDS <= set(rep)
    model = get_model(case)
    values, options = model.resolve({})
    assert rep["case"] == case and rep["method"] == method
    assert rep["params"] == values  # every value used, not only the ones set
    assert rep["options"] == options
    assert rep["status"] == "fully_wound" and isinstance(rep["message"], str) and rep["message"]
    assert set(rep["final"]) == {"x", "v", "S", "omega", "r"}
    assert all(isinstance(v, float) for v in rep["final"].values())
    assert rep["final"]["x"] == pytest.approx(values["l"], abs=1e-8)
    assert isinstance(rep["events"], list) and rep["events"]
    for ev in rep["events"]:
        assert set(ev) == {"name", "t", "t_error", "x", "v"}
        assert isinstance(ev["name"], str) and all(isinstance(ev[k], float) for k in "txv")
    assert rep["events"][-1]["name"] == "fully_wound"
    assert rep["events"][-1]["t"] == rep["t_final"]
    assert 0 <= rep["max_alg_residual"] < 1e-8
    if case in ("ex1", "ex3"):  # the cases whose work of M alone balances their energy
        assert isinstance(rep["energy_balance_error"], float) and rep["energy_balance_error"] < 1e-3
    else:
        assert rep["energy_balance_error"] is None
    # the CLI reports what the API computes
    tr = simulate(case, method=method)
    assert rep["t_final"] == tr.t_final and rep["final"] == tr.final


def test_simulate_human_summary(capsys):
    rc, out, err = run(capsys, "simulate", "circumferential")
    assert rc == 0 and err == ""
    assert "ex1" in out and "fully_wound" in out and "energy balance" in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


def test_simulate_options(capsys):
    rc, out, _ = run(capsys, "simulate", "ex1", "--t-end", "3", "--rtol", "1e-8", "--atol", "1e-10",
                     "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["status"] == "t_end" and rep["t_final"] == pytest.approx(3.0, abs=1e-12)


# -- --set -------------------------------------------------------------------------------------
def test_parse_sets_types():
    got = parse_sets(["M=50", "bending=false", "inertia=annulus", "x0=1e-3", "v0=-2",
                      "differentiate_inertia=TRUE", " flux = pickup ", "gr=2e-2"])
    assert got == {"M": 50.0, "bending": False, "inertia": "annulus", "x0": 0.001, "v0": -2.0,
                   "differentiate_inertia": True, "flux": "pickup", "gr": 0.02}
    assert type(got["M"]) is float and got["bending"] is False and got["differentiate_inertia"] is True


def test_set_reaches_the_simulation(capsys):
    rc, out, err = run(capsys, "simulate", "ex3", "--set", "M=52", "--set", "bending=false",
                       "--set", "inertia=annulus", "--set", "gr=0.03", "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["params"]["M"] == 52.0 and rep["params"]["gr"] == 0.03
    assert rep["options"] == {"bending": False, "inertia": "annulus", "kinematics": "exact"}
    tr = simulate("ex3", {"M": 52, "bending": False, "inertia": "annulus", "gr": 0.03})
    assert rep["t_final"] == tr.t_final

    rc, out, _ = run(capsys, "simulate", "ex1", "--set", "differentiate_inertia=true", "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["options"] == {"differentiate_inertia": True, "wound_gravity": False}
    assert rep["energy_balance_error"] > 1.0  # the mistaken equation breaks the energy balance


# -- bad input ------------------------------------------------------------------------------------
BAD = [
    (["ex1", "--set", "l=0"], "l"), (["ex1", "--set", "m=-3"], "m"), (["ex1", "--set", "Mb=0"], "Mb"),
    (["ex2", "--set", "r=0"], "r"), (["ex3", "--set", "r0=-0.1"], "r0"), (["ex3", "--set", "gr=0"], "gr"),
    (["ex2", "--set", "h=0"], "h"), (["ex2", "--set", "h=80"], "h"), (["ex2", "--set", "x0=81"], "x0"),
    (["ex1", "--set", "x0=-1"], "x0"), (["ex1", "--set", "M=nan"], "M"), (["ex1", "--set", "M=inf"], "M"),
    (["ex1", "--set", "r=1e400"], "r"), (["ex4", "--set", "alpha=-inf"], "alpha"),
    (["ex1", "--set", "M=fifty"], "M"), (["ex1", "--set", "M=true"], "M"),
    (["ex3", "--set", "inertia=anulus"], "inertia"), (["ex2", "--set", "flux=none"], "flux"),
    (["ex1", "--set", "differentiate_inertia=maybe"], "differentiate_inertia"),
    (["ex3", "--set", "bendng=false"], "bendng"), (["ex5"], "ex5"), (["radail"], "radail"),
    (["ex1", "--t-end", "0"], "--t-end: 0.0 is out of range"), (["ex1", "--t-end", "-2"], "--t-end"),
    (["ex1", "--rtol", "1"], "--rtol"), (["ex1", "--rtol", "0"], "--rtol"), (["ex1", "--atol", "2"], "--atol"),
    (["ex1", "--atol", "-1e-9"], "--atol"), (["ex1", "--method", "rk45"], "--method"),
    (["ex1", "--set", "M"], "--set"), (["ex1", "--set", "=5"], "--set"),
    (["ex1", "--t-end", "soon"], "--t-end"),
    (["ex1", "--rtol", "-1e-8"], "--rtol: -1e-08 is out of range"),  # a value, not an option
    # below the unit round-off (IDAS fails at 1e-16): one stated range, named as typed
    (["ex1", "--rtol", "1e-16"], "--rtol: 1e-16 is below what double precision resolves"),
    (["ex1", "--rtol", "1e-300"], "1e-14 <= --rtol < 1"), (["ex1", "--rtol", "1e-15"], "--rtol"),
    (["ex1", "--atol", "0"], "1e-30 <= --atol < 1"),
    (["ex1", "--atol", "1e-300"], "1e-30 <= --atol < 1"),
    (["ex1", "--set", "M=50", "--set", "M=60"], "--set: M is given twice"),
    (["ex1", "--set", "M=\u0665\u0660"], "M:"),  # Arabic-Indic digits are no number here
]


@pytest.mark.parametrize("argv, name", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_one_line_exit_2(capsys, argv, name):
    try:
        rc = main(["simulate", *argv])
    except SystemExit as exc:  # argparse errors exit through the parser
        rc = exc.code
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert name in lines[0] and "Traceback" not in err


def test_bad_input_suggests_the_closest_name(capsys):
    _, _, err = run(capsys, "simulate", "ex3", "--set", "bendng=false")
    assert "did you mean 'bending'" in err
    _, _, err = run(capsys, "simulate", "regulatd")
    assert "did you mean 'regulated'" in err


def test_unwritable_out_folder_is_exit_2(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc, out, err = run(capsys, "simulate", "ex1", "--t-end", "1", "--out", blocker / "sub")
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    # --out itself a file: the argument is named
    rc, out, err = run(capsys, "simulate", "ex1", "--t-end", "1", "--out", blocker)
    assert rc == 2 and len(err.splitlines()) == 1 and "--out" in err and "is a file" in err
    # a target that cannot be written is named, not the temporary file beside it
    (tmp_path / "o" / "ex1_simulation.json").mkdir(parents=True)
    rc, out, err = run(capsys, "simulate", "ex1", "--t-end", "1", "--out", tmp_path / "o")
    assert rc == 2 and len(err.splitlines()) == 1
    assert "ex1_simulation.json: cannot write here" in err and ".tmp" not in err


def test_integration_failure_is_one_line_not_a_traceback(capsys):
    """A SUNDIALS failure must end as 'integration failed' (exit 1, one line).  Today IDAS at
    rtol=1e-12, atol=1e-14 on ex4 fails inside the event location and the raw RuntimeError
    escapes main() (a traceback for the user)."""
    rc, out, err = run(capsys, "simulate", "ex4", "--rtol", "1e-12", "--atol", "1e-14", "--json")
    assert rc in (0, 1)
    if rc == 1:
        assert len(err.splitlines()) == 1 and "integration failed" in err and "t =" in err


# -- real entry point ------------------------------------------------------------------------
def test_subprocess_json_and_bad_input():
    ok = run_subprocess("simulate", "ex1", "--json")
    assert ok.returncode == 0, ok.stderr
    rep = strict_json(ok.stdout)
    assert REPORT_FIELDS <= set(rep) and rep["status"] == "fully_wound"
    assert ok.stderr == ""
    bad = run_subprocess("simulate", "ex2", "--set", "h=90")
    assert bad.returncode == 2 and bad.stdout == ""
    assert len(bad.stderr.splitlines()) == 1 and bad.stderr.startswith("winchocp: error: h:")
    assert "Traceback" not in bad.stderr


# -- --out and --plot -------------------------------------------------------------------------------
def test_out_writes_csv_and_json(capsys, tmp_path):
    out_dir = tmp_path / "new" / "run"
    rc, out, err = run(capsys, "simulate", "ex2", "--out", out_dir, "--json")
    assert rc == 0, err
    rep = json.loads(out)
    files = sorted(p.name for p in out_dir.iterdir())
    assert files == ["ex2_simulation.json", "ex2_trajectory.csv"]  # no temp files left
    assert json.loads((out_dir / "ex2_simulation.json").read_text()) == rep

    text = (out_dir / "ex2_trajectory.csv").read_text()
    header = text.splitlines()[0].split(",")
    assert tuple(header[:len(CSV_COLUMNS)]) == CSV_COLUMNS
    assert header[:9] == ["t", "x", "v", "S", "omega", "r", "ms", "mb", "a"]
    assert len(header) == len(set(header))
    data = np.loadtxt(out_dir / "ex2_trajectory.csv", delimiter=",", skiprows=1, ndmin=2)
    assert data.shape[1] == len(header) and np.all(np.isfinite(data))
    tr = simulate("ex2")
    assert data.shape[0] == tr.t.size
    for k, name in enumerate(("t", "x", "v", "S", "omega", "r", "ms", "mb", "a")):
        np.testing.assert_allclose(data[:, k], getattr(tr, name), rtol=1e-10, atol=1e-9, err_msg=name)
    col = dict(zip(header, data.T))
    assert np.all(np.diff(col["t"]) > 0) and col["x"][-1] == pytest.approx(80.0, abs=1e-8)
    assert set(np.unique(col["mode"])) == {0.0, 1.0}  # ground, then hanging
    assert col["t"][-1] == pytest.approx(rep["t_final"], rel=1e-11)


def test_plot_writes_png(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # without --out the plot goes to the current folder
    rc, out, err = run(capsys, "simulate", "ex4", "--plot", "--json")
    assert rc == 0, err
    json.loads(out)  # --json keeps stdout pure JSON even with --plot
    png = tmp_path / "ex4_trajectory.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ex4_trajectory.png"]


# -- cases -------------------------------------------------------------------------------------------
def test_cases_lists_every_case_and_parameter(capsys):
    rc, out, err = run(capsys, "cases")
    assert rc == 0 and err == ""
    blocks = out.split("\n\n")
    for model in winchocp.MODELS.values():
        block = next(b for b in blocks if b.startswith(model.name))
        for alias in model.aliases:
            assert alias in block.splitlines()[0]
        assert f"t_end = {model.t_end:g} s" in block
        lines = block.splitlines()
        for p in model.parameters:
            line = next(ln for ln in lines if ln.split()[:1] == [p.name])
            assert p.unit in line and f"{p.default:g}" in line, line
        for o in model.options:
            assert any(f"option {o.name}" in ln for ln in lines)
        for e in model.events:
            assert e.name in block


def test_cases_json(capsys):
    rc, out, _ = run(capsys, "cases", "--json")
    listing = strict_json(out)
    assert rc == 0 and [c["case"] for c in listing] == ["ex1", "ex2", "ex3", "ex4"]
    for c in listing:
        model = get_model(c["case"])
        assert [p["name"] for p in c["parameters"]] == [p.name for p in model.parameters]
        for p in c["parameters"]:
            assert {"unit", "default", "range", "description"} <= set(p)
            assert p["default"] == model.parameter_map[p["name"]].default
        assert {o["name"] for o in c["options"]} == set(model.option_map)


# -- atomic writes ------------------------------------------------------------------------------------
def test_write_atomic_creates_and_replaces(tmp_path):
    target = tmp_path / "a" / "b" / "out.txt"
    assert fileio.write_atomic(target, "first\n") == target
    assert target.read_text() == "first\n"
    fileio.write_atomic(target, "second\n")
    assert target.read_text() == "second\n"
    fileio.write_atomic(target, b"\x00\x01bytes")
    assert target.read_bytes() == b"\x00\x01bytes"
    assert os.listdir(target.parent) == ["out.txt"]


def _failing_writes(monkeypatch, write) -> None:
    """Files that fileio opens write through ``write(fh, data)`` (a disk that fails)."""
    real_fdopen = os.fdopen

    class Writer:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()
            return False

        def write(self, data):
            return write(self.fh, data)

        def __getattr__(self, name):
            return getattr(self.fh, name)

    monkeypatch.setattr(fileio.os, "fdopen", lambda fd, mode: Writer(real_fdopen(fd, mode)))


@pytest.mark.parametrize("where", ["replace", "fsync", "write"])
def test_write_atomic_failure_keeps_old_file(tmp_path, monkeypatch, where):
    target = tmp_path / "out.json"
    target.write_text("old content")

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    if where == "replace":
        monkeypatch.setattr(fileio.os, "replace", boom)
    elif where == "fsync":
        monkeypatch.setattr(fileio.os, "fsync", boom)
    else:  # half the data reaches the temp file, then the write fails
        def half_then_fail(fh, data):
            fh.write(data[:len(data) // 2])
            fh.flush()
            boom()
        _failing_writes(monkeypatch, half_then_fail)
    with pytest.raises(OSError):
        fileio.write_atomic(target, "new content that is long enough to be cut in half")
    assert target.read_text() == "old content"
    assert os.listdir(tmp_path) == ["out.json"]  # the temp file was removed


def test_write_atomic_interrupt_keeps_old_file(tmp_path, monkeypatch):
    target = tmp_path / "out.txt"
    target.write_text("old")

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(fileio.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        fileio.write_atomic(target, "new")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["out.txt"]


def test_write_atomic_file_mode_like_plain_open(tmp_path):
    """Outputs (CSV, JSON, PNG) must get the permissions a plain open() would give (0666 &
    ~umask).  write_atomic uses tempfile.mkstemp, whose file is 0600, and renames it: every
    output becomes unreadable to group and others, and replacing a 0644 file makes it 0600."""
    umask = os.umask(0o022)
    os.umask(umask)
    expected = 0o666 & ~umask
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert plain.stat().st_mode & 0o777 == expected
    new = fileio.write_atomic(tmp_path / "new.txt", "x")
    assert new.stat().st_mode & 0o777 == expected
    fileio.write_atomic(plain, "y")
    assert plain.stat().st_mode & 0o777 == expected


def test_output_set_publishes_all_files_or_none(tmp_path):
    """Inside fileio.output_set the files of one command appear together on success, and
    neither they nor temporary files remain after an error or Ctrl-C (an audit found the CSV
    and JSON of `simulate --out --plot` left behind when the PNG could not be written)."""
    old = tmp_path / "old.txt"
    old.write_text("old")
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with fileio.output_set():
                fileio.write_atomic(tmp_path / "a.csv", "a")
                fileio.write_atomic(old, "new")
                assert not (tmp_path / "a.csv").exists() and old.read_text() == "old"  # not yet
                raise exc
        assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"] and old.read_text() == "old"
    with fileio.output_set():
        fileio.write_atomic(tmp_path / "a.csv", "first")
        with fileio.output_set():  # joins the outer set
            fileio.write_atomic(tmp_path / "a.csv", "second")
            fileio.write_atomic(tmp_path / "b.json", "{}")
        assert not (tmp_path / "b.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.json", "old.txt"]
    assert (tmp_path / "a.csv").read_text() == "second"


def test_output_set_nested_block_that_fails_discards_only_its_files(tmp_path):
    with fileio.output_set():
        fileio.write_atomic(tmp_path / "kept.txt", "kept")
        with pytest.raises(ValueError):
            with fileio.output_set():
                fileio.write_atomic(tmp_path / "dropped.txt", "dropped")
                raise ValueError("caught by the caller")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.txt"]


def test_closed_stdout_keeps_the_files(tmp_path):
    """`simulate --out D --json | true`: the JSON cannot be printed (BrokenPipeError), the
    files are written all the same and the exit is quiet (a review: the files were dropped)."""
    out = tmp_path / "D"
    proc = subprocess.Popen([sys.executable, "-m", "winchocp", "simulate", "ex1", "--t-end", "1", "--out",
                             str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})
    proc.stdout.close()  # nobody reads: the JSON hits a closed pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0 and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["ex1_simulation.json", "ex1_trajectory.csv"]


def test_out_as_a_dangling_symlink_is_refused(capsys, tmp_path):
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    rc, _, err = run(capsys, "simulate", "ex1", "--t-end", "1", "--out", tmp_path / "link")
    assert rc == 2 and "symbolic link" in err


def test_simulate_out_writes_nothing_when_one_file_fails(capsys, tmp_path):
    (tmp_path / "ex1_trajectory.png").mkdir()  # the plot cannot be written
    rc, _, err = run(capsys, "simulate", "ex1", "--t-end", "2", "--out", tmp_path, "--plot")
    assert rc == 2 and "ex1_trajectory.png" in err and "Traceback" not in err
    assert [p.name for p in tmp_path.iterdir()] == ["ex1_trajectory.png"]  # no CSV, JSON or temporary


def test_out_folder_that_cannot_be_created_is_refused_before_any_work(capsys):
    rc, _, err = run(capsys, "sweep", "ex3", "--param", "gr", "--from", "0.01", "--to", "0.06",
                     "--num", "50", "--out", "/proc/winchocp-no-such-folder")
    assert rc == 2 and "cannot write here" in err and "Traceback" not in err


# -- reproduce -----------------------------------------------------------------------------------------
def test_reproduce_exits_1_when_an_optimum_is_not_optimal(capsys, tmp_path):
    """taut_margin near g: IPOPT stops without a verified optimum; the figure and the table
    are still written (nothing lost), and the exit code says it (it was 0; an audit)."""
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "hard.toml").write_text('figure = "OCP-X"\ntitle = "hard"\ncase = "ex1"\nkind = "optimize"\n'
                                      'objective = "time"\nintervals = 30\n'
                                      'params = {Mmax = 80, taut_margin = 9.8}\n')
    rc, out, err = run(capsys, "reproduce", "--out", tmp_path / "o", "--cases", folder)
    assert rc == 1 and "not verified optimal" in err and "Traceback" not in err
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["hard.png", "key_numbers.json",
                                                                  "key_numbers.txt"]
    assert out.splitlines()[0].split()[:4] == ["fig", "case", "objective", "status"]  # no empty table


def test_reproduce_only_fig03(capsys, tmp_path):
    out_dir = tmp_path / "figs"
    rc, out, err = run(capsys, "reproduce", "--out", out_dir, "--cases", CASES_DIR, "--only", "fig03")
    assert rc == 0, err
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == ["fig03.png", "key_numbers.json", "key_numbers.txt"]
    assert (out_dir / "fig03.png").read_bytes()[:4] == b"\x89PNG"
    assert out.rstrip("\n") == (out_dir / "key_numbers.txt").read_text().rstrip("\n")  # printed too
    numbers = strict_json((out_dir / "key_numbers.json").read_text())
    rows = numbers["simulations"]
    assert [r["figure"] for r in rows] == ["3", "3"] and {r["case"] for r in rows} == {"ex1"}
    assert all(r["status"] == "fully_wound" for r in rows)
    correct = simulate("ex1", {"M": 49.25}, t_end=12.0)
    mistaken = simulate("ex1", {"M": 49.25, "differentiate_inertia": True}, t_end=12.0)
    assert sorted(r["t_final"] for r in rows) == pytest.approx(
        sorted([correct.t_final, mistaken.t_final]), rel=1e-12)
    assert mistaken.t_final > correct.t_final  # the drag of dJ/dt slows the winding
    assert "fully_wound" in out and f"{correct.t_final:.6g}" in out


def test_reproduce_malformed_case_file(capsys, tmp_path):
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "good.toml").write_text((CASES_DIR / "fig03.toml").read_text())
    (folder / "broken.toml").write_text('figure = "3"\ntitle = [unclosed\n')
    rc, out, err = run(capsys, "reproduce", "--out", tmp_path / "o", "--cases", folder)
    assert rc == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and "broken.toml" in lines[0] and "TOML" in lines[0]
    assert not (tmp_path / "o").exists()  # nothing written before the input was checked


@pytest.mark.parametrize("text, word", [
    ('figure = "3"\ntitle = "t"\ncase = "ex1"\ncolour = "red"\n[[runs]]\nparams = {}\n', "colour"),
    ('figure = "3"\ntitle = "t"\n[[runs]]\nparams = {}\n', "case"),
    # checked before any work, naming the file and what is allowed
    ('figure = "3"\ntitle = "t"\ncase = "ex1"\ny = "xx"\n[[runs]]\nparams = {}\n', "'xx' is not a quantity"),
    ('figure = "3"\ntitle = "t"\ncase = "ex1"\n[[runs]]\nparams = {M = "abc"}\n', "runs[0].params.M"),
    ('figure = "3"\ntitle = "t"\ncase = "ex7"\n[[runs]]\nparams = {}\n', "case: unknown case"),
    # keys of the other kind of figure were silently ignored, settings checked only when reached
    ('figure = "3"\ntitle = "t"\ncase = "ex1"\nobjective = "time"\n[[runs]]\nparams = {}\n',
     "do not apply to a simulate figure"),
    ('figure = "3"\ntitle = "t"\ncase = "ex1"\nmethod = "rk4"\n[[runs]]\nparams = {}\n', "method"),
    ('figure = "3"\ntitle = "t"\ncase = "ex1"\nt_end = -1\n[[runs]]\nparams = {}\n', "t_end"),
    ('figure = "O"\ntitle = "t"\ncase = "ex1"\nkind = "optimize"\nt_end = 3.0\n', "t_end"),
    ('figure = "O"\ntitle = "t"\ncase = "ex1"\nkind = "optimize"\nparams = {Mmaxx = 80}\n', "Mmaxx"),
    ('figure = "O"\ntitle = "t"\ncase = "ex1"\nkind = "optimize"\nintervals = -5\n', "intervals"),
    ('figure = "O"\ntitle = "t"\ncase = "ex1"\nkind = "optimize"\nobjective = "fast"\n', "objective"),
])
def test_reproduce_invalid_case_file_names_file(capsys, tmp_path, text, word):
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "odd.toml").write_text(text)
    rc, _, err = run(capsys, "reproduce", "--out", tmp_path / "o", "--cases", folder)
    assert rc == 2 and len(err.splitlines()) == 1 and "odd.toml" in err and word in err


def test_reproduce_plots_any_quantity_of_a_run(capsys, tmp_path):
    """The case-file check accepts every quantity of a run (work, mode, the case's extra
    outputs); the plot labels the ones it has no text for by their names (it raised KeyError)."""
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "w.toml").write_text('figure = "w"\ntitle = "work"\ncase = "ex1"\ny = "work"\nt_end = 2.0\n'
                                   '[[runs]]\nparams = {}\n')
    rc, _, err = run(capsys, "reproduce", "--out", tmp_path / "o", "--cases", folder)
    assert rc == 0, err
    assert (tmp_path / "o" / "w.png").stat().st_size > 1000


def test_reproduce_unknown_only(capsys, tmp_path):
    rc, _, err = run(capsys, "reproduce", "--out", tmp_path, "--cases", CASES_DIR, "--only", "fig3")
    assert rc == 2 and len(err.splitlines()) == 1 and "fig3" in err and "did you mean 'fig03'" in err


def test_optimize_help_states_the_defaults(capsys):
    from winchocp.ocp.problem import OCP_PARAMETERS

    rc, out, _ = run(capsys, "optimize", "--help")
    text = " ".join(out.split())
    assert rc == 0
    assert f"Mmax = {OCP_PARAMETERS['Mmax'][1]:g} N m" in text
    assert f"taut_margin = {OCP_PARAMETERS['taut_margin'][1]:g} N/kg" in text


def test_optimize_json_names_every_value_used(capsys):
    rc, out, _ = run(capsys, "optimize", "ex1", "--intervals", "20", "--json")
    data = strict_json(out)
    assert data["params"]["Mmax"] == 80.0 and data["params"]["m"] == 20.0
    assert data["options"] == {"differentiate_inertia": False, "wound_gravity": False}


def test_method_name_is_case_insensitive_like_case_names(capsys):
    rc, out, _ = run(capsys, "simulate", "EX1", "--method", "CVODES", "--t-end", "1", "--json")
    assert rc == 0 and strict_json(out)["method"] == "cvodes"



def test_optimize_unknown_name_does_not_offer_M(capsys):
    """M is the control of the optimal-control problem: the list of allowed names must not
    offer it (it did, and then refused it; an audit)."""
    rc, _, err = run(capsys, "optimize", "ex1", "--set", "Mmaxx=80")
    allowed = err.split("allowed:")[1]
    assert rc == 2 and "did you mean 'Mmax'" in err
    assert "M" not in [n.strip(" ,)\n") for n in allowed.split()]


def test_simulate_help_states_the_tolerance_ranges(capsys):
    from winchocp.simulation.driver import ATOL_MIN, RTOL_MIN

    rc, out, _ = run(capsys, "simulate", "--help")
    text = " ".join(out.split())
    assert rc == 0 and f"{RTOL_MIN:g} <= R < 1" in text and f"{ATOL_MIN:g} <= A < 1" in text


def test_an_unexpected_exception_is_one_line_and_exit_1(capsys, monkeypatch):
    import winchocp.cli.simulate_cmd as cmd

    def broken(args):
        raise ZeroDivisionError("a defect")
    monkeypatch.setattr(cmd, "run_cases", broken)
    rc, out, err = run(capsys, "cases")
    assert rc == 1 and err.count("\n") == 1 and "internal error (ZeroDivisionError: a defect)" in err
    monkeypatch.setenv("WINCHOCP_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(["cases"])


def test_threshold_non_convergence_is_one_line_exit_1(capsys, monkeypatch):
    """A Newton solve that does not converge is said as such (it was reported as an
    'integration failed' at a made-up t = 0)."""
    threshold_module = importlib.import_module("winchocp.thresholds")
    from winchocp.errors import ConvergenceError

    def fail(*args, **kwargs):
        raise ConvergenceError("threshold: Newton did not converge", math.nan)
    monkeypatch.setattr(threshold_module, "threshold", fail)
    rc, out, err = run(capsys, "threshold", "ex3")
    assert rc == 1 and out == "" and err.strip() == "winchocp: no convergence: threshold: Newton did not converge"
    assert issubclass(ConvergenceError, RuntimeError)


# -- exit 1 always says why; choices in any letter case -------------------------------------------
def test_objective_and_control_in_any_letter_case(capsys):
    rc = main(["optimize", "ex1", "--objective", "TIME", "--control", "Constant", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0 and json.loads(out)["objective"] == "time"


@pytest.mark.parametrize("command, module, function, status", [
    (["optimize", "ex1"], "winchocp.ocp", "optimize", "not_converged"),
    (["threshold", "ex1"], "winchocp.thresholds", "threshold", "verification_failed"),
])
def test_exit_1_says_why_on_stderr(capsys, monkeypatch, command, module, function, status):
    import dataclasses

    package = importlib.import_module(module)
    real = getattr(package, function)

    def failing(*args, **kwargs):
        return dataclasses.replace(real(*args, **kwargs), status=status, message="the reason, in words")
    monkeypatch.setattr(package, function, failing)
    rc = main(command)
    out, err = capsys.readouterr()
    assert rc == 1
    said = f"not optimal ({status}): the reason, in words; nothing written" if function == "optimize" else \
        f"threshold {status}: the reason, in words"
    assert err.strip() == f"winchocp: {said}"


def test_a_plot_into_an_unwritable_folder_is_refused_before_the_run(capsys, monkeypatch):
    monkeypatch.chdir("/proc")
    monkeypatch.setattr(importlib.import_module("winchocp.simulation"), "simulate",
                        lambda *a, **k: pytest.fail("the run started"))
    rc = main(["simulate", "ex1", "--plot"])
    out, err = capsys.readouterr()
    assert rc == 2 and err.startswith("winchocp: error: --plot: ") and len(err.splitlines()) == 1


def test_out_below_a_file_is_one_line_exit_2(capsys, tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "ex1", "--out", str(tmp_path / "notes.txt" / "run")])
    out, err = capsys.readouterr()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "cannot write here" in err


def test_a_full_disk_names_the_file(capsys, tmp_path, monkeypatch):
    import errno

    def full(fh, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    _failing_writes(monkeypatch, full)
    rc = main(["simulate", "ex1", "--out", str(tmp_path / "run")])
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.strip() == f"winchocp: error: {tmp_path / 'run' / 'ex1_trajectory.csv'}: cannot write: No space left on device"
    assert not (tmp_path / "run").exists() or list((tmp_path / "run").iterdir()) == []
