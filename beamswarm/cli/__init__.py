"""Command-line interface: ``beamswarm <command> ...``.

Each command lives in its own module with ``register(subparsers)``, which adds its
parser and sets ``func``. :func:`main` is the one guard around every command:

* a :class:`~beamswarm.errors.BeamswarmError` (bad input, a refused size, a solver that
  failed) and a bad command line become one line on stderr and exit status 2;
* a closed standard output (``beamswarm ... | head``) ends the command silently, exit
  status 141 (128 + SIGPIPE, what a tool killed by the signal reports);
* Ctrl-C is one line and exit status 130; every warning is one line (no library source line);
* anything else is a bug: one line ``internal error: ...`` and exit status 1, the traceback
  with ``--debug`` (before or after the command).
"""

from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..errors import BeamswarmError
from . import bench as _bench
from . import link as _link
from . import nash as _nash
from . import simulate as _simulate
from . import solve as _solve
from . import study as _study
from . import sweep as _sweep
from . import warmup as _warmup

_COMMANDS = [_solve, _simulate, _sweep, _study, _bench, _link, _nash, _warmup]

#: Exit statuses of :func:`main`.
EXIT_ERROR, EXIT_INTERNAL, EXIT_PIPE, EXIT_INTERRUPT = 2, 1, 141, 130


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line naming the command (``--help`` for the usage)."""

    def error(self, message):
        text = " ".join(str(message).split())
        self.exit(EXIT_ERROR, f"{self.prog}: error: {text} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="beamswarm",
        description="Mean field theory checked against brute-force N-agent Monte Carlo.",
    )
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an internal error (a bug) instead of one line")
    parser.add_argument("--version", action="version", version=f"beamswarm {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for module in _COMMANDS:
        module.register(sub)
    for p in sub.choices.values():
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


#: Library argument names and the flags that set them, for error messages.
FLAGS = {"n_agents": "--agents", "replicates": "--replicates", "steps": "--steps", "batch_size": "--batch-size",
         "seed": "--seed", "threads": "--threads",
         "time_points": "--time-points", "snr_db": "--snr-db", "workers": "--workers"}


def _in_flags(exc) -> str:
    """The error's message on one line, with the library argument it starts with (``n_agents = 5: ...``)
    written as the command-line flag (``--agents 5: ...``)."""
    text = " ".join(str(exc).split())
    field = getattr(exc, "field", None)
    if field in FLAGS and text.startswith(f"{field} = "):
        return f"{FLAGS[field]} {text[len(field) + 3:]}"
    return text


def _silence_stdout() -> None:
    """Point the standard output at /dev/null, so that the interpreter's final flush of a closed pipe
    raises nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):   # pragma: no cover - no file descriptor
        pass


def _one_line_warnings(name):
    """``warnings.showwarning`` for a command: each warning one line on stderr, without the source line
    of the library that raised it (``beamswarm sweep: warning: batch file ... computing it again``)."""
    from ..errors import BeamswarmWarning

    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        kind = "" if issubclass(category, BeamswarmWarning) else f"{category.__name__}: "
        try:
            print(f"{name}: warning: {kind}{text}", file=sys.stderr if file is None else file)
        except (OSError, ValueError):   # pragma: no cover - stderr closed
            pass

    return show


def main(argv=None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"beamswarm {args.command}"
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warnings(name)
            status = int(args.func(args) or 0)
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_PIPE
    except BeamswarmError as exc:
        print(f"{name}: error: {_in_flags(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPT
    except MemoryError as exc:
        # a size no estimate caught (every path estimates its arrays first, beamswarm.budget)
        print(f"{name}: error: out of memory ({type(exc).__name__}: {' '.join(str(exc).split())}); reduce the "
              f"sizes (agents, replicates, steps)", file=sys.stderr)
        return EXIT_ERROR
    except Exception as exc:
        if args.debug:
            raise
        text = " ".join(str(exc).split())
        if len(text) > 300:
            text = text[:297] + "..."
        print(f"{name}: internal error: {type(exc).__name__}: {text} (rerun with --debug for the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
