"""Signals sent to real ``winchocp`` processes, and what they leave behind.

SIGINT ends a command with exit code 130 and ``winchocp: interrupted``, SIGTERM with 143
and ``winchocp: terminated``; neither publishes a file.  A process killed outright
(SIGKILL) cannot clean up: its temporary files are removed by the next write into the
folder.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from winchocp import fileio

COMMAND = [sys.executable, "-m", "winchocp"]


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONHASHSEED="0", PYTHONUNBUFFERED="1")
    env.pop("WINCHOCP_DEBUG", None)
    return subprocess.Popen(COMMAND + args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for(proc: subprocess.Popen, text: str, limit: float = 60.0) -> None:
    """Read the child's progress lines (stderr) until one contains ``text`` (the command is
    at work there)."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if text in line:
            return
        if not line and proc.poll() is not None:
            break
    pytest.fail(f"the command never printed {text!r}")


@pytest.mark.parametrize("signum, code, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
@pytest.mark.parametrize("moment", ["imports", "first figure", "optimal hoists"])
def test_a_signal_stops_reproduce_and_publishes_nothing(tmp_path, signum, code, word, moment):
    out = tmp_path / "figures"
    proc = _start(["reproduce", "--out", str(out)], tmp_path)
    if moment == "imports":
        time.sleep(0.3)  # the interpreter is up and importing
    else:
        _wait_for(proc, "[1/12]" if moment == "first figure" else "[9/12]")
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == -signum:  # arrived before the interpreter installed any handler
        pytest.skip("signal arrived before Python started")
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1] == f"winchocp: {word}"
    assert "Traceback" not in err
    assert not out.exists() or list(out.iterdir()) == []


def test_a_killed_reproduce_leaves_nothing_that_the_next_run_keeps(tmp_path):
    out = tmp_path / "figures"
    proc = _start(["reproduce", "--out", str(out)], tmp_path)
    _wait_for(proc, "[4/12]")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    left = [p.name for p in out.iterdir()] if out.exists() else []
    assert all(name.endswith(".tmp") for name in left)  # nothing published, maybe staged files
    done = _start(["simulate", "ex1", "--out", str(out)], tmp_path)
    _, err = done.communicate(timeout=120)
    assert done.returncode == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["ex1_simulation.json", "ex1_trajectory.csv"]


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    stale = tmp_path / f".fig.png.winchocp-{gone.pid}-abc123.tmp"
    live = tmp_path / f".fig.png.winchocp-{os.getppid()}-def456.tmp"  # a process that runs
    foreign = tmp_path / ".notes.txt.tmp"  # not ours: left alone
    for p in (stale, live, foreign):
        p.write_text("x")
    fileio.write_atomic(tmp_path / "result.json", "{}")
    assert not stale.exists() and live.exists() and foreign.exists()
    assert (tmp_path / "result.json").read_text() == "{}"


def test_closed_stdout_is_one_line_exit_2(tmp_path):
    proc = subprocess.run(COMMAND + ["cases"], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True, timeout=60, close_fds=True,
                          preexec_fn=lambda: os.close(1))
    assert proc.returncode == 2
    assert proc.stderr.strip() == "winchocp: error: standard output is closed; nothing can be printed"


def test_no_raw_warning_reaches_the_terminal(tmp_path):
    proc = subprocess.run(COMMAND + ["simulate", "ex1", "--t-end", "1e308"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    assert "Warning" not in proc.stderr and proc.stderr == ""


# -- interrupts through the Python API ------------------------------------------------------------
# Each call runs in a child process that prints "ready" when the work starts; the test sends
# SIGINT after a delay.  CasADi turns an interrupt inside SUNDIALS or IPOPT into an error (or,
# for IPOPT, a return status): it must reach the caller as KeyboardInterrupt, never be taken
# for a numerical failure and retried (which let runs finish with other numbers).
API_CALLS = {
    "simulate idas": 'wc.simulate("ex3", {"gr": 0.044}, t_end=3e4)',
    "simulate cvodes": 'wc.simulate("ex3", {"gr": 0.044}, t_end=3e4, method="cvodes")',
    "simulate_many serial": 'wc.simulate_many("ex3", [{"gr": g, "M": 60} for g in np.linspace(0.005, 0.06, 2000)], workers=1, '
                            't_end=200)',
    "simulate_many workers": 'wc.simulate_many("ex3", [{"gr": g, "M": 60} for g in np.linspace(0.005, 0.06, 4000)], '
                             't_end=200, workers=2)',
    "sweep": 'wc.sweep("ex3", "gr", np.linspace(0.005, 0.06, 2000))',
    "optimize (inside IPOPT)": 'wc.optimize("ex4", "time", intervals=3000, refine=False)',
}


@pytest.mark.parametrize("call", list(API_CALLS))
def test_an_interrupt_reaches_the_python_caller(tmp_path, call):
    # the package's modules (CasADi with them) are imported before "ready": the signal is
    # meant for the work, not for an extension module's initialisation
    script = ("import sys, time\nimport numpy as np\nimport winchocp as wc\n"
              "import winchocp.ocp, winchocp.simulation, winchocp.thresholds\n"
              "print('ready', flush=True)\nt0 = time.monotonic()\n"
              f"try:\n    {API_CALLS[call]}\n    print('finished', time.monotonic() - t0)\n"
              "except KeyboardInterrupt:\n    print('interrupted', time.monotonic() - t0)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert out.split()[0] == "interrupted", (out, err)
    assert "Traceback" not in err


CLI_CALLS = {
    "simulate": ["simulate", "ex3", "--set", "gr=0.044", "--t-end", "3e4", "--json", "--out", "out"],
    "sweep": ["sweep", "ex3", "--param", "gr", "--from", "0.005", "--to", "0.06", "--num", "3000", "--out", "out"],
    "optimize": ["optimize", "ex4", "--objective", "time", "--intervals", "3000", "--json", "--out", "out"],
}


@pytest.mark.parametrize("command", list(CLI_CALLS))
def test_an_interrupted_command_prints_and_publishes_nothing(tmp_path, command):
    proc = _start(CLI_CALLS[command], tmp_path)
    time.sleep(2.5)  # imports done, the work under way
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert out == "" and err.strip().splitlines()[-1] == "winchocp: interrupted"
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []
