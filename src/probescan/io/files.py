"""Reading and writing files with errors that name the file: the one place for it.

Writes go to a hidden file beside the target, then are renamed over it, so an
interrupted write (a crash, a full disk) never leaves half a file where a good one was.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from probescan.errors import InputError, ProbescanError


def read_bytes(path: str | os.PathLike, *, what: str = "a file") -> bytes:
    """The whole file.

    Parameters
    ----------
    path : path
    what : str
        What the file should be, for the message when it is a directory
        (``"an image"``, ``"a sequence file"``).

    Raises
    ------
    InputError
        No such file, a directory, or unreadable (permissions, I/O error).
    """
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except IsADirectoryError:
        raise InputError(str(path), f"is a directory, not {what}") from None
    except OSError as exc:
        raise InputError(str(path), f"cannot be read ({exc.strerror or exc})") from None


def read_text(path: str | os.PathLike, *, what: str = "a file") -> str:
    """The whole file as UTF-8 text; errors as :func:`read_bytes`, and for binary data."""
    data = read_bytes(path, what=what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(str(path), "not a text file (not UTF-8): binary data?") from None


def parse_json(path: str | os.PathLike, text: str, *, hint: str = ""):
    """The JSON document in ``text``, read from ``path``.

    Raises
    ------
    InputError
        ``text`` is not JSON: names the file, the line and column, then ``hint``.
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            str(path), f"not JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}{hint}"
        ) from None


def _file_above(path: Path) -> Path | None:
    """The nearest existing folder above ``path`` when it is not a folder (a file there)."""
    for parent in path.parents:
        if os.path.lexists(parent):
            return None if parent.is_dir() else parent
    return None


def check_output_file(path: str | os.PathLike) -> Path:
    """``path`` as a file to write: not a folder, and not under a file.

    A missing parent folder is left to the writer (some make it, the others say so).

    Raises
    ------
    InputError
        ``path`` is a folder, or the nearest existing path above it is a file.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(str(path), "cannot write: is a directory")
    above = _file_above(path)
    if above is not None:
        raise InputError(str(path), f"cannot write: {above} is a file, not a folder")
    return path


def check_output_folder(path: str | os.PathLike) -> Path:
    """``path`` as a folder to write into (made when missing): not a file, not under one.

    Raises
    ------
    InputError
        ``path`` is a file, or the nearest existing path above it is one.
    """
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise InputError(str(path), "cannot write into it: is a file, not a folder")
    above = _file_above(path)
    if above is not None:
        raise InputError(str(path), f"cannot make the folder: {above} is a file, not a folder")
    return path


def _discard(tmp: Path) -> None:
    try:
        tmp.unlink(missing_ok=True)
    except OSError:  # under a file, or gone with its folder: nothing was left there
        pass


@contextmanager
def parsing(path: str | os.PathLike, what: str) -> Iterator[None]:
    """Around a reader's parsing of a file's content: whatever Python error malformed
    content provokes (a list where a number belongs, an integer too large, a stray
    newline in a CSV field...) becomes an :class:`InputError` naming the file.

    Parameters
    ----------
    path : path
    what : str
        What the file should be, for the message (``"sequence file"``).
    """
    try:
        yield
    except ProbescanError:
        raise
    except (ArithmeticError, AttributeError, IndexError, KeyError, TypeError, ValueError,
            csv.Error) as exc:  # fmt: skip
        raise InputError(str(path), f"malformed {what} ({type(exc).__name__}: {exc})") from None


def write_atomic(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> None:
    """Write a file through ``write(file)`` into a temporary beside it, then rename.

    Raises
    ------
    InputError
        The folder is missing or is a file, the target is a directory, or the write
        failed (the temporary is removed and an earlier file at ``path`` is left
        untouched).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as file:
            write(file)
        os.replace(tmp, path)
    except FileNotFoundError:
        _discard(tmp)
        raise InputError(str(path), f"cannot write: no folder {path.parent}") from None
    except IsADirectoryError:
        _discard(tmp)
        raise InputError(str(path), "cannot write: is a directory") from None
    except NotADirectoryError:
        _discard(tmp)
        check_output_file(path)
        raise InputError(str(path), "cannot write: a path above it is a file") from None
    except OSError as exc:
        _discard(tmp)
        raise InputError(str(path), f"cannot write ({exc.strerror or exc})") from None


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 text as :func:`write_atomic` does."""
    write_atomic(path, lambda file: file.write(text.encode("utf-8")))
