"""What the commands share: the parser class, consoles, JSON on stdout, progress on stderr.

stdout carries the result only (a table, or with ``--json`` exactly one JSON object);
progress and notes go to stderr, so ``probescan ... --json | jq`` always works.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

# Tables piped to a file or a pager are not squeezed into 80 columns.
_PIPED_WIDTH = 120


def stdout_console() -> Console:
    """A console on the current ``sys.stdout`` (plain text when it is not a terminal)."""
    console = Console(file=sys.stdout, highlight=False)
    if not console.is_terminal:
        console = Console(file=sys.stdout, highlight=False, width=_PIPED_WIDTH)
    return console


def stderr_console() -> Console:
    return Console(file=sys.stderr, highlight=False)


def print_json(obj: Any) -> None:
    """One JSON object on stdout, and nothing else."""
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False, default=_plain) + "\n")


def _plain(value: Any) -> Any:
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if tolist is not None:
        return tolist()
    return str(value)


@contextmanager
def progress_on_stderr() -> Iterator[Any]:
    """A ``progress(step, done, total)`` callback drawing rich bars on stderr.

    Bars are drawn only when stderr is a terminal; otherwise the callback does nothing
    (a log file gets no escape codes).
    """
    console = stderr_console()
    if not console.is_terminal:
        yield None
        return
    bars = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    )
    tasks: dict[str, Any] = {}

    def progress(step: str, done: int, total: int) -> None:
        if step not in tasks:
            tasks[step] = bars.add_task(step, total=total)
        bars.update(tasks[step], completed=done, total=total)

    with bars:
        yield progress


def print_warnings(warnings: Iterable[str]) -> None:
    """Each warning as one ``probescan: warning: ...`` line on stderr."""
    for warning in warnings:
        print(f"probescan: warning: {' '.join(str(warning).split())}", file=sys.stderr)


class UsageError(Exception):
    """A command line that does not make sense; reported with exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` instead of printing usage and exiting."""

    def error(self, message: str):  # argparse's hook for every usage error
        command = self.prog.removeprefix("probescan").strip()
        where = f"{command}: " if command else ""
        raise UsageError(f"{where}{message} (see '{self.prog} --help')")


def add_world_options(parser: argparse.ArgumentParser, seed_help: str) -> None:
    """``--seed`` and ``--noise-scale``: what changes the virtual rig's world."""
    parser.add_argument("--seed", type=int, default=0, help=seed_help)
    parser.add_argument(
        "--noise-scale",
        type=float,
        default=1.0,
        metavar="K",
        help="scale every noise source (1 realistic, 0 noiseless)",
    )


def add_debug_option(parser: argparse.ArgumentParser) -> None:
    """``--debug`` after a subcommand too (where users type it), without overriding it."""
    parser.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS
    )
