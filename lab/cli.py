"""The `lab` command line: one entry point, one place that turns bad input into a clear message.

Exit codes: 0 success; 1 a run that did not complete (or a file that is not intact); 2 bad input or
a refusal (no traceback); 3 a bug in lab (with its traceback and a line saying so).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from lab import __version__

COMMANDS = {  # name -> (module, one-line help): `lab --help` and `lab --version` import none of them
    "model": ("model_cmd", "initial deformation, failure and bending angle of an actuator"),
    "run": ("run_cmd", "run a protocol on a bench (default: the simulated bench)"),
    "inspect": ("inspect_cmd", "status, reason, protocol and sample count of a run file"),
    "instruments": ("instruments_cmd", "list VISA resources and serial ports"),
    "fit": ("fit_cmd", "fit model parameters to the bending angle of one or more runs"),
    "report": ("report_cmd", "summary and figure of a run file"),
    "design": ("design_cmd", "design studies: prestretch map and parameter sweeps (Figs. 10-12)"),
    "sim": ("sim_cmd", "the simulated rig as a separate process (lab sim serve)"),
    "commission": ("commission_cmd", "measure on the rig what no manual confirms (gates lab run --arm)"),
    "rig": ("rig_cmd", "who holds a rig's instruments; free a rig a watchdog holds (lab rig release)"),
    "runs": ("runs_cmd", "a table of every run in a folder; a specimen's history (--sample)"),
    "export": ("export_cmd", "a run's samples as CSV (attributes and units as # lines)"),
}


def _user_errors() -> tuple[type[BaseException], ...]:
    """What bad input, a refusal or the outside world raise; anything else is a bug."""
    from analysis.errors import InputError
    from drivers.errors import InstrumentError, SafetyError

    return (InputError, OSError, SafetyError, InstrumentError)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported (its options and its code), the other
    commands are listed with their one-line help, so that start-up does not pay for numba and SciPy."""
    p = argparse.ArgumentParser(prog="lab", description="Spring-roll bending actuator lab: model, run, analyse.")
    p.add_argument("--version", action="version", version=f"lab {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for mod in _command_modules(command):
        if isinstance(mod, str):
            sub.add_parser(mod, help=COMMANDS[mod][1], add_help=False)
        else:
            mod.add_parser(sub)
    return p


def _command_modules(command: str | None = None) -> list:
    """Each command as its module if it is the one asked for (or all with None), else its name."""
    out = []
    for name, (module, _) in COMMANDS.items():
        if command is None or name == command:
            out.append(importlib.import_module(f"lab.commands.{module}"))
        else:
            out.append(name)
    return out


def _command_of(argv: list[str]) -> str:
    """The subcommand argv names: its first word that is not an option (lab's own options take no
    value), or "" for none."""
    return next((a for a in argv if not a.startswith("-")), "")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    user_errors = _user_errors()
    try:
        return int(args.func(args) or 0)
    except user_errors as exc:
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
