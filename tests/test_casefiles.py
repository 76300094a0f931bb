"""Case files: every malformed file is refused at load, before anything runs, with one line
naming the file and the key (exit code 2 of ``winchocp reproduce``).

Each case below is a file written to a temporary folder and run through
``winchocp.cli.main(["reproduce", ...])``; the simulation, the optimisation and the plots are
replaced by functions that fail the test if called, so a check made only after some work
has started is caught.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

import winchocp.ocp
import winchocp.plotting
import winchocp.simulation
from winchocp.cli import casefiles, main
from winchocp.errors import ParameterError

ROOT = Path(__file__).resolve().parent.parent

SIMULATE = '''figure = "3"
title = "case 1"
caption = "a caption"
case = "ex1"
y = "x"
t_end = 1.0

[[runs]]
label = "first"
params = { M = 49.25 }
style = "-"

[[runs]]
label = "second"
params = { M = 60 }
style = "--"
'''

OPTIMIZE = '''figure = "OCP-1"
title = "case 1, time-optimal"
case = "ex1"
kind = "optimize"
objective = "time"
params = { Mmax = 80 }
'''


def _sim(**changes) -> str:
    """The simulate file with top-level keys replaced (a value None drops the key), written
    before the first [[runs]] table."""
    return _changed(SIMULATE, changes)


def _opt(**changes) -> str:
    return _changed(OPTIMIZE, changes)


def _changed(text: str, changes: dict) -> str:
    head, sep, runs = text.partition("[[runs]]")
    lines = [ln for ln in head.splitlines() if ln.split("=")[0].strip() not in changes]
    lines += [f"{key} = {value}" for key, value in changes.items() if value is not None]
    return "\n".join(lines) + "\n\n" + sep + runs


def _run_table(old: str, new: str) -> str:
    """The simulate file with one line of its first run replaced."""
    assert old in SIMULATE
    return SIMULATE.replace(old, new, 1)


# (file contents, key the error must name)
MALFORMED = [
    (b'figure = "\xff3"\n' + SIMULATE.encode(), "line 1"),
    (b'title = "case 1"\n\n# \xe9t\xe9\n' + SIMULATE.encode(), "line 3"),
    (_sim(kind='["simulate"]'), "kind"),
    (_sim(kind='"simulation"'), "kind"),
    (_sim(kind="1"), "kind"),
    (_opt(params='"x"'), "params"),
    (_opt(params="[1]"), "params"),
    (_sim(params="{ M = 50 }"), "params"),  # a key of an optimize figure
    (_run_table("params = { M = 49.25 }", 'params = "x"'), "runs[0].params"),
    (_run_table("params = { M = 49.25 }", "params = [1]"), "runs[0].params"),
    (_run_table("params = { M = 49.25 }", "params = { M = [1] }"), "runs[0].params.M"),
    (_run_table("params = { M = 49.25 }", 'params = { M = "49" }'), "runs[0].params.M"),
    (_run_table("params = { M = 49.25 }", "params = { M = 1979-05-27 }"), "runs[0].params.M"),
    (_run_table("params = { M = 49.25 }", 'params = { differentiate_inertia = "maybe" }'),
     "runs[0].params.differentiate_inertia"),
    (_run_table("params = { M = 49.25 }", "params = { Mm = 1 }"), "runs[0].params.Mm"),
    (_sim().split("[[runs]]")[0] + "runs = [1, 2]\n", "runs[0]"),
    (_sim().split("[[runs]]")[0] + 'runs = "abc"\n', "runs"),
    (_sim().split("[[runs]]")[0] + "runs = []\n", "runs"),
    (_sim().split("[[runs]]")[0], "runs"),
    (_sim().split("[[runs]]")[0] + '[runs]\nlabel = "one"\n', "runs"),
    (_run_table('label = "first"', 'colour = "red"'), "runs[0].colour"),
    (_run_table('label = "first"', "label = 3"), "runs[0].label"),
    (_run_table('label = "first"', 'label = "$\\\\foo$"'), "runs[0].label"),
    (_run_table('style = "-"', 'style = "qq"'), "runs[0].style"),
    (_run_table('style = "-"', "style = 1"), "runs[0].style"),
    (SIMULATE.replace('style = "--"', 'style = "-.-"'), "runs[1].style"),
    (_sim(y="3"), "y"),
    (_sim(y="[]"), "y"),
    (_sim(y="{ a = 1 }"), "y"),
    (_sim(y='["x", 3]'), "y[1]"),
    (_sim(y='["x", "xx"]'), "y[1]"),
    (_sim(y='"xx"'), "y"),
    (_sim(x="5"), "x"),
    (_sim(x='"nowhere"'), "x"),
    (_sim(styles="5"), "styles"),
    (_sim(styles="[]"), "styles"),
    (_sim(styles='["--", "qq"]'), "styles[1]"),
    (_sim(styles='["--", 2]'), "styles[1]"),
    (_sim(ylabel="1"), "ylabel"),
    (_sim(ylabel='"$x^$"'), "ylabel"),
    (_sim(title="1"), "title"),
    (_sim(title='"$\\\\frac{1}$"'), "title"),
    (_sim(title=None), "title"),
    (_sim(caption="[]"), "caption"),
    (_sim(title='"$' + "{" * 2000 + "x" + "}" * 2000 + '$"'), "title"),  # RecursionError in mathtext
    (_sim(caption='"$\\\\nosuchsymbol$ in a caption"'), "caption"),
    (_sim(figure="3"), "figure"),
    (_sim(figure=None), "figure"),
    (_sim(case="1"), "case"),
    (_sim(case='"ex7"'), "case"),
    (_sim(case=None), "case"),
    (_sim(t_end='"12"'), "t_end"),
    (_sim(t_end="true"), "t_end"),
    (_sim(t_end="nan"), "t_end"),
    (_sim(t_end="inf"), "t_end"),
    (_sim(t_end="0"), "t_end"),
    (_sim(t_end="-1.5"), "t_end"),
    (_sim(t_end="1979-05-27T07:32:00"), "t_end"),
    (_sim(method="1"), "method"),
    (_sim(method='"rk4"'), "method"),
    (_sim(method='["idas"]'), "method"),
    (_sim(colour='"red"'), "colour"),
    (_opt(t_end="3.0"), "t_end"),
    (_opt(objective="1"), "objective"),
    (_opt(objective='"fast"'), "objective"),
    (_opt(objective='["time"]'), "objective"),
    (_opt(intervals="2.5"), "intervals"),
    (_opt(intervals="true"), "intervals"),
    (_opt(intervals="1"), "intervals"),
    (_opt(intervals='"30"'), "intervals"),
    (_opt(degree="0"), "degree"),
    (_opt(degree='"3"'), "degree"),
    (_opt(degree="10"), "degree"),
    (_opt(params="{ Mmaxx = 80 }"), "params.Mmaxx"),
    (_opt(params='{ Mmax = "80" }'), "params.Mmax"),
    (_opt(params="{ Mmax = 30 }"), "params.Mmax"),  # too small to hold the rope: infeasible
    (_opt(params="{ target = -1 }"), "params.target"),
    (_opt(params="{ M = 50 }"), "params.M"),  # the control of the problem
    (_opt(case='"ex9"'), "case"),
    (_opt(kind='"Optimize"'), "kind"),
]


def forbidden_from_reproduce(function):
    """``function``, failing the test when ``reproduce`` itself calls it (the checks of an
    optimize file simulate to find out whether the target is in reach: those calls pass)."""
    def guarded(*args, **kwargs):
        if sys._getframe(1).f_code.co_filename.endswith("reproduce_cmd.py"):
            raise AssertionError(f"{function.__name__} started before the case files were checked")
        return function(*args, **kwargs)
    return guarded


@pytest.fixture
def nothing_runs(monkeypatch):
    """Every solver and plot that ``reproduce`` calls fails the test if reproduce calls it
    (reproduce_cmd imports them from their folders when it runs)."""
    for module, name in ((winchocp.simulation, "simulate"), (winchocp.ocp, "optimize"),
                         (winchocp.plotting, "plot_figure"), (winchocp.plotting, "plot_optimal")):
        monkeypatch.setattr(module, name, forbidden_from_reproduce(getattr(module, name)))


def _reproduce(capsys, folder: Path, out: Path) -> tuple[int, str, str]:
    try:
        code = main(["reproduce", "--cases", str(folder), "--out", str(out)])
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("text, key", MALFORMED, ids=[f"{k}-{i}" for i, (_, k) in enumerate(MALFORMED)])
def test_a_malformed_case_file_is_one_line_naming_file_and_key(capsys, tmp_path, nothing_runs, text, key):
    folder = tmp_path / "cases"
    folder.mkdir()
    # good files sorted first: they would run first if the folder were not checked whole
    (folder / "a_good.toml").write_text(SIMULATE)
    (folder / "a_good_optimum.toml").write_text(OPTIMIZE)
    path = folder / "odd.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    with pytest.raises(ParameterError) as info:
        casefiles.load(path)
    assert info.value.name == f"{path}: {key}"
    out = tmp_path / "out"
    code, stdout, stderr = _reproduce(capsys, folder, out)
    assert code == 2 and stdout == ""
    assert "Traceback" not in stderr and "internal error" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"winchocp: error: {path}: {key}: "), stderr
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("make", [Path.mkdir, os.mkfifo, lambda p: p.symlink_to(p.parent / "nowhere")],
                         ids=["folder", "pipe", "dangling link"])
def test_what_is_not_a_file_but_named_like_one_is_refused_at_load(capsys, tmp_path, nothing_runs, make):
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "a_good.toml").write_text(SIMULATE)
    make(folder / "sub.toml")
    code, _, stderr = _reproduce(capsys, folder, tmp_path / "out")
    assert code == 2 and len(stderr.splitlines()) == 1 and "sub.toml: is not a regular file" in stderr


@pytest.mark.parametrize("text, words", [
    (SIMULATE + "n = 1" + "0" * 5000 + "\n", "not valid TOML: Exceeds the limit"),
    ('figure = "again"\n' + SIMULATE, "not valid TOML"),
    ("x = " + "[" * 5000 + "\n", "not valid TOML: arrays or tables nested too deeply"),
])
def test_a_file_that_is_not_toml_names_the_file(capsys, tmp_path, nothing_runs, text, words):
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "odd.toml").write_text(text)
    code, stdout, stderr = _reproduce(capsys, folder, tmp_path / "out")
    assert code == 2 and stdout == "" and len(stderr.splitlines()) == 1
    assert stderr.startswith(f"winchocp: error: {folder / 'odd.toml'}: {words}"), stderr


def test_the_shipped_case_files_load():
    specs = casefiles.load_all(ROOT / "cases")
    assert len(specs) == len(list((ROOT / "cases").glob("*.toml")))
    fig03 = next(s for s in specs if s.stem == "fig03")
    assert fig03.t_end == 12.0 and fig03.y == ("x",) and [r.style for r in fig03.runs] == ["-", "--"]
    assert {s.kind for s in specs} == {"simulate", "optimize"}


def test_a_case_file_with_every_key_loads(tmp_path):
    """Strings for one-element arrays, a byte-order mark, styles as matplotlib takes them,
    formulas that parse, escaped dollars."""
    path = tmp_path / "full.toml"
    text = _sim(y='["x", "v"]', styles='["C1o-", "red"]', ylabel='"$x$ and $v$"', method='"CVODES"',
                x='"t"', title='"a \\\\$5 winch, $\\\\omega$"', t_end="2")
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    spec = casefiles.load(path)
    assert spec.y == ("x", "v") and spec.styles == ("C1o-", "red") and spec.t_end == 2.0
    assert spec.method == "CVODES" and spec.runs[1].params == {"M": 60}
    opt = tmp_path / "opt.toml"
    opt.write_text(_opt(intervals="30", degree="3", objective='"Effort"'))
    spec = casefiles.load(opt)
    assert (spec.kind, spec.intervals, spec.degree, spec.objective) == ("optimize", 30, 3, "Effort")


def test_texts_on_several_lines_keep_the_progress_and_the_table_one_line_each(capsys, tmp_path):
    folder = tmp_path / "cases"
    folder.mkdir()
    (folder / "lines.toml").write_text('figure = "3\\nb"\ntitle = "two\\nlines"\ncase = "ex1"\nt_end = 0.5\n'
                                       '[[runs]]\nlabel = "a\\nlabel"\nparams = { M = 60 }\n')
    code, stdout, stderr = _reproduce(capsys, folder, tmp_path / "out")
    assert code == 0, stderr
    assert stderr.splitlines()[0] == "[1/1] Fig. 3 b: two lines" and len(stderr.splitlines()) == 2
    table = (tmp_path / "out" / "key_numbers.txt").read_text().splitlines()
    assert len(table) == 2 and table[1].split()[:4] == ["3", "b", "ex1", "a"]
