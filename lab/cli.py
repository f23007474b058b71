"""The `lab` command line: one entry point, one place that turns bad input into a clear message.

Exit codes: 0 success; 1 a run that did not complete (or a file that is not intact); 2 bad input or
a refusal (no traceback); 3 a bug in lab (with its traceback and a line saying so).
"""

from __future__ import annotations

import argparse
import sys
import traceback

from analysis.errors import InputError
from drivers.errors import InstrumentError, SafetyError
from lab import __version__
from lab.commands import design_cmd, fit_cmd, inspect_cmd, instruments_cmd, model_cmd, report_cmd, run_cmd, sim_cmd

# what bad input, a refusal or the outside world raise; anything else is a bug
USER_ERRORS: tuple[type[BaseException], ...] = (InputError, OSError, SafetyError, InstrumentError)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lab", description="Spring-roll bending actuator lab: model, run, analyse.")
    p.add_argument("--version", action="version", version=f"lab {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for mod in _command_modules():
        mod.add_parser(sub)
    return p


def _command_modules():
    return [model_cmd, run_cmd, inspect_cmd, instruments_cmd, fit_cmd, report_cmd, design_cmd, sim_cmd]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        print(f"lab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lab {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception:  # noqa: BLE001 - a bug: show it, and say that it is one
        traceback.print_exc()
        print(f"lab {args.command}: internal error: this is a bug in lab, not a problem with your input; "
              "please report it with the traceback above", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
