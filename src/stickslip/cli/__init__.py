"""Command-line interface: a thin layer over the Python API.

One module per command (:mod:`.simulate`, :mod:`.map`, ...), each with ``add(subparsers)``
(its parser and options) and ``run(args) -> int`` (the exit status); what they share is in
:mod:`.common`. Bad input gives one line on stderr and exit status 2; an interrupt exits 130
(Ctrl-C) or 143 (SIGTERM, taken the same way: message, checkpoint kept, lock released).
"""
from __future__ import annotations

import os
import sys

from .. import __version__, signals
from .. import validation as v
from ..signals import exit_status
from . import (
    analyze,
    calibrate,
    compare,
    explore,
    map,
    modes,
    reflection,
    reproduce,
    selfcheck,
    sensitivity,
    simulate,
    torque_drag,
    tune,
    warmup,
)
from .common import (
    UNITS,
    Parser,
    apply_bit_speed,
    axis_arg,
    check_outputs,
    control_from_args,
    load_params,
    parse_bounds,
    parse_gains,
    print_json,
    tuning_choices,
    workers_arg,
)

_Parser = Parser  # the name of the flat module's one-line parser

#: the subcommands in the order ``stickslip --help`` lists them
COMMANDS = (simulate, map, tune, compare, sensitivity, selfcheck, reproduce, analyze,
            calibrate, modes, reflection, torque_drag, explore, warmup)

__all__ = ["UNITS", "apply_bit_speed", "axis_arg", "build_parser", "check_outputs",
           "control_from_args", "load_params", "main", "parse_bounds", "parse_gains",
           "print_json", "script", "tuning_choices", "workers_arg"]


def build_parser() -> Parser:
    p = Parser(prog="stickslip", description="Torsional stick-slip of drill-strings. " + UNITS)
    p.add_argument("--version", action="version", version=f"stickslip {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add(sub)
    return p


#: options whose value is a range A:B that may start with a minus (``--window -5:1``):
#: argparse would read "-5:1" as an option
RANGE_OPTIONS = ("--window",)


def _join_ranges(argv):
    """``--window -5:1`` as ``--window=-5:1``."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in RANGE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and ":" in argv[i + 1]:
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv=None) -> int:
    parser = build_parser()
    a = parser.parse_args(_join_ranges(sys.argv[1:] if argv is None else list(argv)))
    with signals.terminate_as_interrupt():
        return _run(a)


def _run(a) -> int:
    try:
        return a.func(a)
    except v.InputError as e:
        sys.stderr.write(f"stickslip {a.command}: error: {v.one_line(e)}\n")
        return 2
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as e:  # e.g. the disk filled up or the folder vanished while running
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        sys.stderr.write(f"stickslip {a.command}: error: {e.strerror or v.one_line(e)}{where}\n")
        return 1
    except MemoryError:
        sys.stderr.write(f"stickslip {a.command}: error: out of memory; use a smaller grid, "
                         "horizon or batch\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write(f"stickslip {a.command}: interrupted\n")
        return exit_status()


def script():
    """The console script: :func:`main`, then exit at once with its status.

    The outputs are complete and on disk when main returns; Python's own shutdown then takes
    0.3-0.5 s (measured: thread pools, compiled libraries), with its signal handlers already
    reset, so a Ctrl-C or kill in that time exited 130/143 without a word: a finished run
    reported as killed. Nothing is left to do, so the process ends here."""
    status = main()
    signals.exit_on_late_interrupt(status)
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except BrokenPipeError:  # stdout closed early (piped into head): as _run does
            status = status or 1
        except (OSError, ValueError):
            pass
    os._exit(status)
