"""The ``winchocp`` command (``python -m winchocp``, and the installed script).

A signal that arrives while the command line's modules are being imported is kept and
reported as any other (exit 130 for SIGINT, 143 for SIGTERM, one line, no traceback):
:func:`run` holds SIGINT and SIGTERM until :func:`winchocp.cli.main` installs its own
handlers.
"""
import os
import signal
import sys


def run() -> int:
    early: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: early.append(signum)) for s in held}
    try:
        from .cli import main

        code = 0 if early else main()  # main() installs its own handlers while it runs
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if early:  # arrived before main() took over, or after it finished
        word, code = ("terminated", 143) if early[0] == signal.SIGTERM else ("interrupted", 130)
        print(f"winchocp: {word}", file=sys.stderr)
    if code in (130, 143):
        # stopped by a signal, perhaps inside an extension module's import or call: leave
        # without the interpreter's finalisation, which would run that module's half-made
        # state (the output set has been discarded, the message printed)
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(run())
