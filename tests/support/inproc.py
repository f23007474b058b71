"""`lab` called in this process, as a command line would (argv, exit code, stdout, stderr), for tests
whose subject is a command's input, output and exit code, not the process around it: a `lab` start
costs a Python, NumPy, SciPy and numba import, and the kernels' load, each time. Tests of signals,
crashes, isolation, the installed entry point or the environment start real processes instead."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
from pathlib import Path


def lab(*args: str, cwd: str | Path | None = None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``lab ARGS`` run by ``lab.cli.main`` here; the result as subprocess.run would give it (text)."""
    from lab.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse: --help, --version, a usage error
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["lab", *args], code, out.getvalue(), err.getvalue())
