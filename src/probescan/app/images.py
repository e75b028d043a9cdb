"""Image files in, grey arrays out, with errors that name the file and the problem."""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from probescan.camera.grey import to_grey
from probescan.errors import InputError
from probescan.io.files import read_bytes

_DIGITS = re.compile(r"(\d+)")


def natural_key(text: str) -> tuple:
    """Sort key that orders embedded numbers by value: ``im2`` before ``im10``."""
    return tuple(int(part) if part.isdigit() else part for part in _DIGITS.split(text))


def expand_glob(pattern: str | os.PathLike) -> list[Path]:
    """The files matching a glob pattern (``~`` expanded, ``**`` recursive), natural-sorted.

    Directories are left out. An empty list when nothing matches: callers decide
    whether that is an error.
    """
    pattern = os.path.expanduser(str(pattern))
    paths = [Path(p) for p in glob.glob(pattern, recursive=True)]
    return sorted((p for p in paths if p.is_file()), key=lambda p: natural_key(str(p)))


def load_gray(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as a grey array, keeping its bit depth.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    ndarray of shape (H, W), uint8 or uint16
        Colour images are converted to grey (OpenCV's BGR weights); alpha is dropped.

    Raises
    ------
    InputError
        The file is missing, cannot be read, is not an image OpenCV decodes (or is
        truncated), or holds pixels other than 8 or 16-bit integers.
    """
    path = Path(path)
    data = read_bytes(path, what="an image")
    if not data:
        raise InputError(str(path), "is empty (0 bytes), not an image")
    image = _decode_quietly(data)
    if image is None:
        raise InputError(
            str(path), "not an image OpenCV can decode (corrupt, truncated or not an image)"
        )
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(str(path), f"has {image.dtype} pixels; expected 8 or 16-bit integers")
    try:
        return np.ascontiguousarray(to_grey(image))
    except ValueError as exc:
        raise InputError(str(path), str(exc)) from None


def _decode_quietly(data: bytes) -> np.ndarray | None:
    # imdecode on bytes we read (the read errors above are ours to word), with OpenCV's
    # log silenced: its decoders print "[ERROR] ... IHDR chunk" lines on stderr for
    # broken files, which would break the CLI's one-line errors.
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    finally:
        cv2.utils.logging.setLogLevel(level)


@dataclass(frozen=True, eq=False)
class ImagePairs:
    """Stereo image pairs loaded from two globs, paired by sorted file name.

    Attributes
    ----------
    left_paths, right_paths : tuple of Path
        The files, natural-sorted; pair ``i`` is ``(left_paths[i], right_paths[i])``.
    left, right : tuple of ndarray of shape (H, W), uint8 or uint16
        The grey images, one size per camera.
    """

    left_paths: tuple[Path, ...]
    right_paths: tuple[Path, ...]
    left: tuple[np.ndarray, ...]
    right: tuple[np.ndarray, ...]

    @property
    def names(self) -> list[str]:
        """One name per pair, ``"left01.jpg|right01.jpg"``."""
        return [
            f"{a.name}|{b.name}" for a, b in zip(self.left_paths, self.right_paths, strict=True)
        ]

    def __len__(self) -> int:
        return len(self.left)


def describe_files(paths: Sequence[Path]) -> str:
    """A short name for a list of files: ``left01.jpg..left25.jpg`` or the one name."""
    if not paths:
        return "(no files)"
    if len(paths) == 1:
        return str(paths[0])
    last = paths[-1].name if paths[-1].parent == paths[0].parent else str(paths[-1])
    return f"{paths[0]}..{last}"


def load_pairs(left_glob: str | Sequence[str], right_glob: str | Sequence[str]) -> ImagePairs:
    """Load the stereo pairs matched by two globs.

    Parameters
    ----------
    left_glob, right_glob : str or sequence of str
        Glob patterns (or file names, as a shell expands an unquoted glob) of the left and
        right camera's images; the i-th left file in natural order pairs with the i-th
        right file.

    Returns
    -------
    ImagePairs

    Raises
    ------
    InputError
        A glob matches no file (names the glob), both globs match the same files, the
        counts differ (gives both), an image cannot be read (names it), or the images
        of one camera differ in size (names the file and both sizes).
    """
    left_paths = _match(left_glob, "left")
    right_paths = _match(right_glob, "right")
    left_glob, right_glob = _shown(left_glob), _shown(right_glob)
    if set(left_paths) & set(right_paths):
        raise InputError(
            f"{left_glob} and {right_glob}",
            "the left and right globs match the same file(s), e.g. "
            f"{sorted(set(left_paths) & set(right_paths))[0]}",
        )
    if len(left_paths) != len(right_paths):
        raise InputError(
            f"{left_glob} and {right_glob}",
            f"{len(left_paths)} left image(s) but {len(right_paths)} right image(s); "
            "pairs need one of each",
        )
    left = _load_one_size(left_paths)
    right = _load_one_size(right_paths)
    return ImagePairs(tuple(left_paths), tuple(right_paths), tuple(left), tuple(right))


def _shown(globs: str | Sequence[str]) -> str:
    return globs if isinstance(globs, str) else " ".join(globs)


def _match(globs: str | Sequence[str], which: str) -> list[Path]:
    # Several patterns are, typically, the files of an unquoted glob the shell expanded.
    patterns = [globs] if isinstance(globs, str) else list(globs)
    found = {p for pattern in patterns for p in expand_glob(pattern)}
    if not found:
        raise InputError(_shown(globs), f"no files match this {which} glob")
    return sorted(found, key=lambda p: natural_key(str(p)))


def _load_one_size(paths: Sequence[Path]) -> list[np.ndarray]:
    images = []
    for path in paths:
        image = load_gray(path)
        if images and image.shape != images[0].shape:
            h0, w0 = images[0].shape
            h, w = image.shape
            raise InputError(
                str(path), f"is {w}x{h} but {paths[0].name} is {w0}x{h0}; one camera, one size"
            )
        images.append(image)
    return images


def refuse_output_among_inputs(
    output: str | os.PathLike, inputs: Sequence[str | os.PathLike]
) -> None:
    """Refuse an output file that is one of the inputs (by any path that resolves to it:
    relative, through ``..`` or a symbolic link, a hard link to it).

    Raises
    ------
    InputError
        Naming the output and the input it would overwrite.
    """
    out = Path(output)
    target = out.resolve()
    for path in inputs:
        path = Path(path)
        same = path.resolve() == target
        if not same and out.exists() and path.exists():
            try:
                same = os.path.samefile(out, path)
            except OSError:
                same = False
        if same:
            raise InputError(
                str(output), f"is one of the inputs ({path}): refusing to overwrite it"
            )
