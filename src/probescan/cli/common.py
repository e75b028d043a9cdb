"""What the commands share: the parser class, consoles, JSON on stdout, progress on stderr,
and the argument types that check numbers and output paths as the command line is read.

stdout carries the result only (a table, or with ``--json`` exactly one JSON object);
progress and notes go to stderr, so ``probescan ... --json | jq`` always works.

A number out of its range is a usage error (exit status 2) before anything runs, and its
range is printed in ``--help`` (:class:`Parser` adds it to the option's help); an output
under a regular file is an :class:`~probescan.errors.InputError` naming the path (exit
status 1), before anything is computed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from probescan.io.files import check_output_file, check_output_folder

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
    """argparse that raises :class:`UsageError` instead of printing usage and exiting, and
    adds a :class:`Number` type's range to the option's help."""

    def error(self, message: str):  # argparse's hook for every usage error
        command = self.prog.removeprefix("probescan").strip()
        where = f"{command}: " if command else ""
        raise UsageError(f"{where}{message} (see '{self.prog} --help')")

    def add_argument(self, *args, **kwargs):
        kind, text = kwargs.get("type"), kwargs.get("help")
        if isinstance(kind, Number) and text is not argparse.SUPPRESS:
            kwargs["help"] = f"{text}; {kind.range_text}" if text else kind.range_text
        return super().add_argument(*args, **kwargs)


class Number:
    """An argparse type: a whole or a finite real number within a range.

    Parameters
    ----------
    kind : {int, float}
    low, high : number, optional
        The bounds (None: unbounded on that side).
    low_open : bool
        Whether ``low`` itself is excluded (``> low`` rather than ``>= low``).

    Reals are always finite: ``nan`` and ``inf`` are refused whatever the range.
    """

    def __init__(
        self, kind: type, low: float | None = None, high: float | None = None, *,
        low_open: bool = False,
    ):  # fmt: skip
        self.kind, self.low, self.high, self.low_open = kind, low, high, low_open
        self.__name__ = "whole number" if kind is int else "number"  # argparse's messages

    @property
    def range_text(self) -> str:
        """The range as ``--help`` shows it, e.g. ``a whole number from 0 to 4294967295``."""
        what = "a whole number" if self.kind is int else "a finite number"
        low, high = (None if b is None else f"{b:g}" if self.kind is float else str(b)
                     for b in (self.low, self.high))  # fmt: skip
        if low is not None and high is not None and not self.low_open:
            return f"{what} from {low} to {high}"
        parts = []
        if low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {low}")
        if high is not None:
            parts.append(f"<= {high}")
        return f"{what} {' and '.join(parts)}" if parts else what

    def __call__(self, text: str) -> int | float:
        try:
            value = int(text, 10) if self.kind is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.range_text}, got {text!r}") from None
        if self.kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected {self.range_text}, got {text!r}")
        below = self.low is not None and (value <= self.low if self.low_open else value < self.low)
        if below or (self.high is not None and value > self.high):
            raise argparse.ArgumentTypeError(f"expected {self.range_text}, got {text!r}")
        return value


def int_range(low: int | None = None, high: int | None = None) -> Number:
    """Whole numbers from ``low`` to ``high`` (inclusive; None: unbounded)."""
    return Number(int, low, high)


def float_range(low: float | None = None, high: float | None = None, *, low_open=False) -> Number:
    """Finite reals from ``low`` (excluded with ``low_open``) to ``high``."""
    return Number(float, low, high, low_open=low_open)


def positive_float(high: float | None = None) -> Number:
    """Finite reals above zero (up to ``high``)."""
    return Number(float, 0.0, high, low_open=True)


SEED = int_range(0, 2**32 - 1)
"""Seeds of the virtual rig's randomness (numpy's seeds are non-negative)."""
BINNING = float_range(1.0, 16.0)
"""Camera binning of the virtual paper rig (1: its 1600x1200 cameras, 16: 100x75)."""
NOISE_SCALE = float_range(0.0, 100.0)
"""Factor on every noise source of the virtual rig (0 noiseless, 1 realistic)."""
PRESSES = int_range(1, 100_000)
"""Trigger presses to wait for (a day of probing at one press a second is 86,400)."""
SECONDS = positive_float(1e6)
"""A timeout, s (at most 11.6 days)."""
PROJECTOR_PX = int_range(2, 16384)
"""A projector's width or height, pixels."""
PHASE_STEPS = int_range(3, 256)
"""Phase-shift steps of a sequence (three at least determine a phase)."""


def output_file(text: str) -> str:
    """An argparse type: a file to write, not a folder nor under a regular file.

    Raises :class:`~probescan.errors.InputError` naming the path (exit status 1)."""
    check_output_file(text)
    return text


def output_folder(text: str) -> str:
    """An argparse type: a folder to write into (made when missing), not under a file."""
    check_output_folder(text)
    return text


def add_world_options(parser: argparse.ArgumentParser, seed_help: str) -> None:
    """``--seed`` and ``--noise-scale``: what changes the virtual rig's world."""
    parser.add_argument("--seed", type=SEED, default=0, help=seed_help)
    parser.add_argument(
        "--noise-scale",
        type=NOISE_SCALE,
        default=1.0,
        metavar="K",
        help="scale every noise source (1 realistic, 0 noiseless)",
    )


def add_debug_option(parser: argparse.ArgumentParser) -> None:
    """``--debug`` after a subcommand too (where users type it), without overriding it."""
    parser.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS
    )
