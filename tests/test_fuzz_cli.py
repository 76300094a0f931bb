"""Fuzzing the command line and the case files (hypothesis, derandomised by conftest.py).

(a) Argument lists for every command, mixing valid and invalid flags and values (numbers in
odd forms, empty and very long strings, other scripts' digits, unknown names, repeated
--set), run in-process: the exit code is 0, 1 or 2, no traceback, a failure is one line
naming winchocp, and a failed command leaves no file behind.  Commands whose valid runs
are expensive (optimize, reproduce) always carry one invalid argument that is checked before
any work; simulate, threshold and sweep also run valid requests, kept cheap (short spans,
few sweep values).

(b) Case-file contents: documents of the known keys with values of every TOML type (and
unknown keys, and corrupted bytes), written by a small TOML writer: ``casefiles.load``
accepts the file or raises ParameterError named after it, never anything else, and
``reproduce --cases`` agrees: a refused file is one line and exit 2 with nothing written
and nothing run; an accepted simulate file is simulated (the parameters checked by a
short real simulation, the runs replaced by stand-ins) and plotted, so that every check of
the line styles and texts has happened at load.
"""
from __future__ import annotations

import contextlib
import datetime
import io
import math
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import winchocp.ocp
import winchocp.simulation
from winchocp.cli import casefiles, main
from winchocp.errors import IntegrationError, ParameterError

ROOT = Path(__file__).resolve().parent.parent
CASES = ["ex1", "ex2", "ex3", "ex4", "circumferential", "ground", "radial", "regulated"]
ODD_CASES = ["EX1", " ex2", "ex5", "ex01", "", "٥", "ex1\x00", "x" * 300, "-", "--", "ex1\nex2"]
NAMES = ["M", "l", "m", "Mb", "r", "r0", "g", "x0", "v0", "h", "gr", "alpha", "differentiate_inertia",
         "flux", "bending", "inertia", "Mmax", "T", "target", "taut_margin", "v_max", "dM_max"]
ODD_NAMES = ["", "MM", "m ", "Μ", "M\x00", "n" * 500, "=", "x0=1"]
#: numbers in odd forms, and things that are not numbers
ODD_NUMBERS = ["1e400", "-1e400", "nan", "NaN", "inf", "-inf", "-0", "0", "٥٠", "0x10", "", " ", "1_000",
               "1e-400", "１", "½", "5e-324", "1e308", "-1e-8", "9" * 400, "\u200b5", "five", "\x00", "ä",
               "1,5", "+5", ".5", "5.", "-", "--", "x" * 5000, "--json", "true", "None", "1\n2", "\r0",
               "5\x0b", "\u2028"]
SMALL_SPANS = ["0.01", "0.3", "1", "2.5e-1"]


class _Mix:
    """How valid and invalid values mix: ``clean`` draws valid values only, else a valid
    value three times in four."""

    def __init__(self, clean: bool):
        self.clean = clean

    def __call__(self, good: st.SearchStrategy, odd: st.SearchStrategy) -> st.SearchStrategy:
        return good if self.clean else st.one_of(good, good, good, odd)

    def numbers(self, good: list[str]) -> st.SearchStrategy[str]:
        odd = st.one_of(st.sampled_from(ODD_NUMBERS), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                        st.integers(-10**30, 10**30).map(str), st.text(max_size=12))
        return self(st.sampled_from(good), odd)

    def set_item(self) -> st.SearchStrategy[str]:
        if self.clean:  # names every case has, values in their ranges
            return st.builds(lambda n, v: f"{n}={v}", st.sampled_from(["M", "m", "Mb", "g", "v0"]),
                             st.sampled_from(["50", "60", "49.25", "1", "30"]))
        name = self(st.sampled_from(NAMES), st.sampled_from(ODD_NAMES))
        value = self(st.sampled_from(["50", "49.25", "60", "1", "true", "false", "paper", "annulus", "pickup"]),
                     st.sampled_from(ODD_NUMBERS))
        return self(st.builds(lambda n, v: f"{n}={v}", name, value),
                    st.sampled_from(["M", "=5", "M==5", "M=5=6", " = ", "M = 50"]))


def _flag(flag: str, values: st.SearchStrategy[str]) -> st.SearchStrategy[list[str]]:
    return values.map(lambda v: [flag, v])


UNKNOWN_FLAGS = st.sampled_from([["--bogus"], ["-x"], ["--t_end", "1"], ["--set"], ["--"], ["-"],
                                 ["--json=1"], ["--out"], ["extra"], ["--sett", "M=1"], ["-h"]])


def _common(mix: _Mix, out: str, file: str) -> dict:
    """Flags shared by several commands, with valid and invalid values."""
    outs = mix(st.just(out), st.sampled_from([file, "", "\x00", "o" * 300, f"{file}/below"]))
    return {"set": _flag("--set", mix.set_item()), "out": _flag("--out", outs),
            "json": st.just(["--json"]), "unknown": st.just(["--json"]) if mix.clean else UNKNOWN_FLAGS}


def _argv(command: str, required: list, flags: list, poison: st.SearchStrategy | None):
    """``[command, required..., flag tokens...]`` (one required argument sometimes left out),
    with ``poison`` (an invalid argument checked before any work) last when given."""
    @st.composite
    def build(draw) -> list[str]:
        head = [draw(r) for r in required]
        if head and not draw(st.integers(0, 9)):
            head.pop(draw(st.integers(0, len(head) - 1)))
        tokens = draw(st.lists(st.one_of(*flags), max_size=5)) if flags else []
        tail = draw(poison) if poison is not None else []
        return [command] + [t for tok in head + tokens for t in tok] + tail
    return build()


def _commands(mix: _Mix, out: str, file: str, empty: str) -> st.SearchStrategy[list[str]]:
    common = _common(mix, out, file)
    case = mix(st.sampled_from(CASES), st.sampled_from(ODD_CASES)).map(lambda c: [c])
    int_odd = st.sampled_from(["0", "1", "-1", "2.5", "1e400", "", "nan", "10**6", "٠", "x", "9" * 400,
                               "0x10", "1000000"])
    simulate = _argv("simulate", [case], [
        common["set"], common["out"], common["json"], common["unknown"],
        _flag("--method", mix(st.sampled_from(["idas", "cvodes", "IDAS", "CVodes"]),
                                  st.sampled_from(["rk4", "", "idas\x00"]))),
        _flag("--t-end", mix.numbers(SMALL_SPANS)), _flag("--rtol", mix.numbers(["1e-8", "1e-6"])),
        _flag("--atol", mix.numbers(["1e-10", "1e-8"])), st.just(["--plot"])], None)
    threshold = _argv("threshold", [case], [common["set"], common["json"], common["unknown"],
                                            _flag("--max-torque", mix.numbers(["200", "1000"]))], None)
    sweep = _argv("sweep", [case, _flag("--param", mix(st.sampled_from(["gr", "g", "l", "alpha", "h"]),
                                                           st.sampled_from(["M", "", "zz", "G"]))),
                            _flag("--from", mix.numbers(["9", "0.5", "1"])), _flag("--to", mix.numbers(["10", "2"])),
                            _flag("--num", mix(st.sampled_from(["1", "2", "3"]), int_odd))],
                  [common["set"], common["out"], common["unknown"], _flag("--max-torque", mix.numbers(["200"]))], None)
    optimize_poison = st.one_of(_flag("--intervals", int_odd), _flag("--degree", st.sampled_from(["0", "10", "x", ""])),
                                _flag("--set", st.sampled_from(["Mmaxx=1", "Mmax=nan", "T=-1", "M=50", "target=-1",
                                                                "Mmax=1e400", "taut_margin=٥"])),
                                _flag("--objective", st.sampled_from(["fast", "", "tim"])),
                                _flag("--control", st.sampled_from(["cubic", ""])), UNKNOWN_FLAGS)
    optimize = _argv("optimize", [case], [
        common["set"], common["out"], common["json"], st.just(["--plot"]),
        _flag("--objective", st.sampled_from(["time", "effort", "peak", "TIME", "fast"])),
        _flag("--intervals", mix(st.sampled_from(["2", "3"]), int_odd)),
        _flag("--degree", st.sampled_from(["1", "2", "0", "10", "٣"])),
        _flag("--control", st.sampled_from(["constant", "linear", "Linear", "cubic"]))], optimize_poison)
    folders = mix(st.just(str(ROOT / "cases")), st.sampled_from([empty, file, f"{empty}/missing", "", "\x00"]))
    reproduce_poison = st.one_of(_flag("--only", st.sampled_from(["fig3", "", "fig03.toml", "٥٠", "f" * 300])),
                                 _flag("--cases", st.sampled_from([empty, file, f"{empty}/missing"])),
                                 UNKNOWN_FLAGS)
    reproduce = _argv("reproduce", [common["out"]], [
        common["unknown"], _flag("--cases", folders),
        _flag("--only", st.sampled_from(["fig03", "fig3", "opt_ex1", "", "x" * 300]))], reproduce_poison)
    cases = _argv("cases", [], [common["json"], common["unknown"]], None)
    top = st.sampled_from([[], ["--version"], ["-h"], ["bogus"], ["--json"], ["Simulate", "ex1"]])
    return st.one_of(simulate, threshold, sweep, optimize, reproduce, cases, top)


def _call(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help, --version and its errors
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _failure_lines(stderr: str) -> list[str]:
    """The lines of stderr besides the progress lines of sweep and reproduce (``[...``)."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith("[")]


@settings(max_examples=220, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_command_lines_end_in_one_line_and_a_known_code(data):
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        work, fixtures = tmp / "work", tmp / "fixtures"
        work.mkdir()
        (fixtures / "empty").mkdir(parents=True)
        (fixtures / "a_file").write_text("not a folder\n")
        paths = str(work / "out"), str(fixtures / "a_file"), str(fixtures / "empty")
        argv = data.draw(st.one_of(_commands(_Mix(False), *paths), _commands(_Mix(True), *paths)), label="argv")
        with contextlib.chdir(work):  # --plot without --out, and sweep, write to the current folder
            code, stdout, stderr = _call(argv)
        assert code in (0, 1, 2), (code, stderr)
        assert "Traceback" not in stderr + stdout and "internal error" not in stderr, stderr
        if code == 0:
            return
        lines = _failure_lines(stderr)
        assert len(lines) == 1, stderr
        assert lines[0].startswith("winchocp: ") or (lines[0].startswith("winchocp ") and ": error: " in lines[0]), \
            stderr
        assert _files(work) == [], (argv, stderr)  # a failed command leaves nothing behind


# -- (b) case-file contents ---------------------------------------------------------------------------
_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t"}


def toml_string(text: str) -> str:
    return '"' + "".join(_TOML_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                         for c in text) + '"'


def toml_value(value) -> str:
    """A value as TOML (inline arrays and tables; keys quoted)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (datetime.datetime, datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(map(toml_value, value)) + "]"
    return "{" + ", ".join(f"{toml_string(k)} = {toml_value(v)}" for k, v in value.items()) + "}"


def toml_document(doc: dict, runs_as_tables: bool) -> str:
    """The document, with ``runs`` as ``[[runs]]`` tables if asked and it is a list of tables."""
    runs = doc.get("runs")
    tables = runs_as_tables and isinstance(runs, list) and runs and all(isinstance(r, dict) for r in runs)
    lines = [f"{toml_string(k)} = {toml_value(v)}" for k, v in doc.items() if not (tables and k == "runs")]
    for run in runs if tables else ():
        lines += ["", "[[runs]]"] + [f"{toml_string(k)} = {toml_value(v)}" for k, v in run.items()]
    return "\n".join(lines) + "\n"


_LEAVES = st.one_of(st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=12), st.dates(),
                    st.datetimes(), st.times())
ANY_VALUE = st.recursive(_LEAVES, lambda inner: st.lists(inner, max_size=3)
                         | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=6)

#: (valid values, values of the right type that are wrong) of each key
TEXTS = (st.one_of(st.text(max_size=16), st.sampled_from(["$x$", "$\\omega$ and $v$", "a $ b", "\\$5", "_hidden",
                                                           "ünïcode ✓", "\x00", "$a$\n$b$", "line\nbreak", ""])),
         st.sampled_from(["$\\foo$", "$x^$", "$$", "$\\frac{1}$", "a\n$x_$", "$x\x00$",
                          "$" + "{" * 2000 + "x" + "}" * 2000 + "$"]))
QUANTITIES = (st.sampled_from(["t", "x", "v", "mode", "work", "S", "a", "mb", "ms", "omega", "power", "r", "taut"]),
              st.sampled_from(["xx", "", "X", "kinetic ", "M"]))
STYLES = (st.sampled_from(["-", "--", ":", "-.", "o-", "r", "C1", "red", "", "1", " ", "C1o--", "none"]),
          st.sampled_from(["qq", "-.-", "C", "--r-", "o o"]))
KEYS = {
    "figure": TEXTS, "title": TEXTS, "caption": TEXTS, "ylabel": TEXTS,
    "case": (st.sampled_from(CASES), st.sampled_from(ODD_CASES[:5])),
    "kind": (st.sampled_from(["simulate", "optimize"]), st.sampled_from(["Simulate", "optimise", ""])),
    "x": QUANTITIES,
    "y": (st.one_of(QUANTITIES[0], st.lists(QUANTITIES[0], min_size=1, max_size=3)),
          st.one_of(QUANTITIES[1], st.lists(st.one_of(QUANTITIES), min_size=2, max_size=3), st.just([]))),
    "styles": (st.lists(STYLES[0], min_size=1, max_size=3), st.lists(STYLES[1], min_size=1, max_size=2)),
    "t_end": (st.floats(0.01, 1.0), st.sampled_from([0, -1.0, math.nan, math.inf, "1", 1e-400])),
    "method": (st.sampled_from(["idas", "cvodes", "IDAS"]), st.sampled_from(["rk4", "", "ida"])),
    "objective": (st.sampled_from(["time", "effort", "peak", "Time"]), st.sampled_from(["fast", "", "times"])),
    "params": (st.fixed_dictionaries({}, optional={"Mmax": st.floats(60, 100)}),
               st.sampled_from([{"Mmaxx": 80}, {"Mmax": 30}, {"Mmax": "80"}, {"M": 50}, {"target": -1},
                                {"Mmax": math.nan}, {"T": 0.0}])),
    "intervals": (st.integers(2, 12), st.sampled_from([1, 0, -5, 2.5, 10**30, True])),
    "degree": (st.integers(1, 9), st.sampled_from([0, 10, 3.0, False])),
}
RUN_KEYS = {
    "label": TEXTS, "style": STYLES,
    "params": (st.fixed_dictionaries({}, optional={"M": st.floats(40, 80)}),
               st.sampled_from([{"Mm": 1}, {"M": "50"}, {"bending": 3}, {"M": [1]}, {"M": math.inf},
                                {"differentiate_inertia": "maybe"}, {"x0": 1e3}])),
}
_KIND_KEYS = {"simulate": ["x", "y", "ylabel", "styles", "t_end", "method"],
              "optimize": ["objective", "params", "intervals", "degree"]}


@st.composite
def case_documents(draw) -> dict:
    """A valid case file's table (the keys of one kind, some left at their defaults), then
    up to three mutations: a value of any TOML type or a wrong one of the right type, a
    required key dropped, an unknown key or a key of the other kind added, in the file or
    in a run."""
    kind = draw(st.sampled_from(["simulate", "simulate", "optimize"]))
    doc = {key: draw(KEYS[key][0]) for key in ("figure", "title", "case")}
    if kind == "optimize" or draw(st.booleans()):
        doc["kind"] = kind
    for key in ["caption"] + _KIND_KEYS[kind]:
        if draw(st.booleans()):
            doc[key] = draw(KEYS[key][0])
    if kind == "simulate":
        doc["runs"] = [{key: draw(RUN_KEYS[key][0]) for key in draw(st.sets(st.sampled_from(sorted(RUN_KEYS))))}
                       for _ in range(draw(st.integers(1, 2)))]
    for _ in range(draw(st.integers(0, 3))):
        _mutate(draw, doc, kind)
    return doc


def _mutate(draw, doc: dict, kind: str) -> None:
    other = "optimize" if kind == "simulate" else "simulate"
    how = draw(st.sampled_from(["any", "wrong", "any", "wrong", "drop", "unknown", "other kind", "run"]))
    if how in ("any", "wrong"):
        key = draw(st.sampled_from(["figure", "title", "case", "kind", "caption"] + _KIND_KEYS[kind]
                                   + (["runs"] if kind == "simulate" else [])))
        doc[key] = draw(ANY_VALUE if how == "any" or key == "runs" else KEYS[key][1])
    elif how == "drop":
        doc.pop(draw(st.sampled_from(["figure", "title", "case", "kind", "runs"])), None)
    elif how == "unknown":
        doc[draw(st.text(max_size=8))] = draw(ANY_VALUE)
    elif how == "other kind":
        key = draw(st.sampled_from(_KIND_KEYS[other] + (["runs"] if other == "simulate" else [])))
        doc[key] = draw(KEYS[key][0]) if key in KEYS else [{}]
    elif isinstance(doc.get("runs"), list) and doc["runs"]:
        runs = doc["runs"]
        i = draw(st.integers(0, len(runs) - 1))
        if not isinstance(runs[i], dict) or not draw(st.integers(0, 5)):
            runs[i] = draw(ANY_VALUE)
        else:
            key = draw(st.sampled_from(sorted(RUN_KEYS) + ["colour"]))
            runs[i][key] = draw(ANY_VALUE if key == "colour" or draw(st.booleans()) else RUN_KEYS[key][1])


class _AnySeries(dict):
    """Every output name of a stand-in trajectory, as one array."""

    def __contains__(self, name) -> bool:
        return True

    def __missing__(self, name):
        return np.linspace(0.0, 1.0, 5)


def _stand_in_simulate(errors: list):
    """A simulate for reproduce: the real one on a short span (so that any parameter load let
    through is caught), then a stand-in trajectory of five points."""
    real = winchocp.simulation.simulate

    def simulate(case, params, method="idas", t_end=None, **settings):
        if not sys._getframe(1).f_code.co_filename.endswith("reproduce_cmd.py"):
            return real(case, params, method=method, t_end=t_end, **settings)  # a check of load
        try:
            real(case, params, method=method, t_end=1e-3)
        except ParameterError as err:
            errors.append(f"simulate refused what load accepted: {err}")
        except IntegrationError:
            pass
        grid = np.linspace(0.0, 1.0, 5)
        return SimpleNamespace(t=grid, x=grid, v=grid, mode=0 * grid, work=grid, extra=_AnySeries(), events=[],
                               status="t_end", t_final=1.0, t_final_error=None)
    return simulate


class _OptimizeReached(BaseException):
    """Raised by the stand-in optimize: reproduce got past every check of an optimize file."""


def _stand_in_optimize(*args, **kwargs):
    raise _OptimizeReached()


#: lines the writer cannot write: TOML errors, integers beyond Python's 4300 digits, deep nesting
RAW_LINES = [b"n = 1" + b"0" * 5000, b"x = " + b"[" * 3000, b'figure = "twice"', b"[runs]", b"[[runs]]",
             b"runs = 5", b"[params]", b'"kind" = "optimize"', b"t_end = 1979-02-30", b"\xef\xbb\xbf",
             b"\x00", b"y = [1, 'x']", b"= 5", b"[[ runs ]]\nlabel = 'a'"]
CORRUPTIONS = st.one_of(st.none(), st.none(), st.none(),
                        st.tuples(st.integers(0, 10**6), st.binary(min_size=1, max_size=2)),
                        st.tuples(st.sampled_from([0, 10**6]), st.sampled_from(RAW_LINES).map(lambda b: b"\n" + b + b"\n")))


@settings(max_examples=180, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=case_documents(), runs_as_tables=st.booleans(), corruption=CORRUPTIONS)
def test_fuzzed_case_files_load_or_name_the_file(doc, runs_as_tables, corruption):
    raw = toml_document(doc, runs_as_tables).encode()
    if corruption is None:
        import tomllib

        tomllib.loads(raw.decode())  # the writer writes TOML
    else:  # bytes inserted anywhere, or a line at the start or the end
        at = corruption[0] % (len(raw) + 1)
        raw = raw[:at] + corruption[1] + raw[at:]
    with tempfile.TemporaryDirectory() as tmp:
        folder, out = Path(tmp) / "cases", Path(tmp) / "out"
        folder.mkdir()
        path = folder / "fuzzed.toml"
        path.write_bytes(raw)
        try:
            spec = casefiles.load(path)
        except ParameterError as err:
            spec = None
            assert err.name.startswith(str(path)), err
        errors: list[str] = []
        with _patched(winchocp.simulation, "simulate", _stand_in_simulate(errors)), \
                _patched(winchocp.ocp, "optimize", _stand_in_optimize):
            try:
                code, stdout, stderr = _call(["reproduce", "--cases", str(folder), "--out", str(out)])
            except _OptimizeReached:
                assert spec is not None and spec.kind == "optimize"
                assert not out.exists() or _files(out) == []
                return
        assert "Traceback" not in stderr and not errors, (errors, stderr)
        if spec is None:
            assert code == 2 and stdout == "" and _failure_lines(stderr) == [stderr.strip()], stderr
            assert stderr.startswith(f"winchocp: error: {path}"), stderr
            assert not out.exists() or _files(out) == []
        else:
            assert spec.kind == "simulate" and code == 0, stderr
            assert _files(out) == ["fuzzed.png", "key_numbers.json", "key_numbers.txt"]
            # one progress line, one line at the end; the table: a head and a row per run
            assert len(stderr.splitlines()) == 2 and stderr.startswith("[1/1] Fig. "), stderr
            assert len([line for line in stdout.splitlines() if line]) == 1 + len(spec.runs), stdout


@contextlib.contextmanager
def _patched(module, name: str, value):
    saved = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, saved)


# -- what the fuzzers found, kept as examples ---------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["simulate", "--", "--rtol", "\r0"],  # argparse quotes unrecognised arguments as typed
    ["simulate", "ex1", "extra\nline", "--json"],
    ["threshold", "ex1", "--max-torque", "1\u20282"],
    ["simulate", "ex1", "--out", "\x00"],  # pathlib finds no such path; creating it raised ValueError
    ["sweep", "ex1", "--param", "g", "--from", "1", "--to", "2", "--num", "1", "--out", "a\x00b"],
])
def test_found_by_fuzzing_one_line_and_no_file(argv, tmp_path):
    with contextlib.chdir(tmp_path):
        code, stdout, stderr = _call(argv)
    assert code == 2 and stdout == "" and len(stderr.splitlines()) == 1, stderr
    assert stderr.startswith("winchocp") and "internal error" not in stderr
    assert _files(tmp_path) == []
