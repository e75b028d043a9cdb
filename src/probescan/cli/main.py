"""The ``probescan`` command: argument parsing, error reporting, exit status.

Each command group is one module of this package with a ``register(subcommands)``
function that adds its parser(s) and sets ``run`` (a function of the parsed arguments
returning the exit status). Adding a command is one entry in :data:`COMMAND_MODULES`.

Exit status: 0 success, 1 bad input or failed estimation (any
:class:`~probescan.errors.ProbescanError`), 2 usage error, 3 internal error (a bug),
130 interrupted. Errors are one line on stderr, ``probescan: error: <file>: <problem>``,
never a traceback unless ``--debug`` is given.
"""

from __future__ import annotations

import importlib
import sys
import traceback
from collections.abc import Sequence

from probescan import __version__
from probescan.cli.common import Parser, UsageError
from probescan.errors import ProbescanError

COMMAND_MODULES = (
    "demo",
    "world",
    "calibrate",
    "calibrate_probe",
    "rig",
    "patterns",
    "sequence",
    "decode",
    "reconstruct",
    "scan",
    "acceptance",
    "trigger",
    "probe",
    "serve",
    "session",
    "fit",
    "inspect",
    "flag",
    "track",
    "bench",
)
"""Modules of ``probescan.cli`` that register subcommands, in the order of ``--help``."""

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_BUG, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def build_parser() -> Parser:
    """The full parser: global options and every registered command."""
    parser = Parser(
        prog="probescan",
        description="Stereo structured-light scanner and optically tracked touch probe.",
        epilog="Exit status: 0 ok, 1 bad input or failed estimation, 2 usage, 3 internal error.",
    )
    parser.add_argument("--version", action="version", version=f"probescan {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of any error (for bug reports)"
    )
    subcommands = parser.add_subparsers(
        title="commands", dest="command", metavar="COMMAND", required=True
    )
    for name in COMMAND_MODULES:
        importlib.import_module(f"probescan.cli.{name}").register(subcommands)
    return parser


def _small_pages() -> None:
    """Ask numpy to leave large arrays on ordinary pages (the process's choice, made once).

    numpy advises the kernel to back every array of 4 MB or more with transparent huge
    pages. Where the kernel answers such advice with a synchronous compaction (the common
    ``madvise`` setting of ``transparent_hugepage/defrag``), the simulator's per-frame
    temporaries fault in slowly: the quick demo spent 33 s of its CPU time in the kernel
    (15 s without the advice) and its calibration stage 16-19 s (4-6 s). A numpy without
    the switch is left as it is."""
    import numpy

    switch = getattr(getattr(numpy, "_core", None), "multiarray", None)
    switch = getattr(switch, "_set_madvise_hugepage", None)
    if switch is not None:
        switch(False)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``probescan`` with ``argv`` (default: the process's arguments); the exit status."""
    _small_pages()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        return _report(exc, EXIT_USAGE)
    except ProbescanError as exc:  # an argument's path checked as it is read (cli.common)
        return _report(exc, EXIT_ERROR)
    except SystemExit as exc:  # --help and --version print and exit
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    debug = bool(getattr(args, "debug", False))
    try:
        return int(args.run(args) or EXIT_OK)
    except UsageError as exc:
        return _report(exc, EXIT_USAGE)
    except ProbescanError as exc:
        if debug:
            traceback.print_exc()
        return _report(exc, EXIT_ERROR)
    except KeyboardInterrupt:
        print("probescan: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: say so in one line, the traceback on request
        if debug:
            traceback.print_exc()
            return _report(f"internal error: {type(exc).__name__}: {exc}", EXIT_BUG)
        return _report(
            f"internal error: {type(exc).__name__}: {exc} (a bug; rerun with --debug for the "
            "traceback)",
            EXIT_BUG,
        )


def _report(message: object, status: int) -> int:
    line = " ".join(str(message).split())
    print(f"probescan: error: {line}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
