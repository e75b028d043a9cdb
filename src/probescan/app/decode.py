"""The decoding workflow: a sequence file and one camera's images in, ``maps.npz`` out.

The images are checked before decoding, each failure named by file: their count
against the sequence, one size and one bit depth, readability, and the exposure:

- **dark frames are errors**: every frame dark, a frame that should be lit (white or a
  phase step) dark, or the white frame no brighter than the black one. "Dark" means
  fewer than 0.1 % of the pixels more than 10 grey levels (8-bit; x257 for 16-bit)
  above zero, or above the black frame. Such a capture decodes to nothing or to
  nonsense: the projector was off, or the images are not in the sequence's order.
- **saturation is a warning**: when more than 1 % of the pixels reach full scale in a
  phase frame (decoding leaves those pixels invalid: clipped fringes bias the phase).
  Binary frames (Gray code, white) may clip without harm and are not checked.
- no pixel decoded at all is an error.
- **the capture must be consistent with the sequence**
  (:func:`~probescan.structured_light.consistency.plausibility`): neighbouring decoded
  pixels see neighbouring projector pixels, and phase frames fit the N-step model. Pure
  noise or frames out of order decode to codes that jump between neighbours, and to
  phase fits that do not fit: under 90 % of the neighbour pairs within 4 projector
  pixels, or a phase residual above 0.5 of the modulation, is an error; under 97 % or
  above 0.25 a warning; both with the figures.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from probescan.app.images import (
    describe_files,
    expand_glob,
    load_gray,
    natural_key,
    refuse_output_among_inputs,
)
from probescan.errors import InputError
from probescan.io.files import write_atomic
from probescan.io.sequence import read_sequence
from probescan.structured_light.consistency import Plausibility, plausibility
from probescan.structured_light.decode import DecodedMaps, decode
from probescan.structured_light.sequence import PatternSequence

MAPS_FORMAT = "probescan.decoded_maps"
MAPS_VERSION = 1
MAP_NAMES = (
    "u",
    "v",
    "valid",
    "modulation",
    "intensity",
    "shadow_contrast",
    "bit_contrast",
    "saturated",
)
"""The arrays of ``maps.npz``, as the fields of :class:`DecodedMaps`; ``info`` holds JSON."""

DARK_LEVEL = 10  # 8-bit grey levels; as decode's default min_shadow_contrast
LIT_FRACTION = 0.001  # a frame with fewer pixels above DARK_LEVEL is dark
SATURATED_WARN_FRACTION = 0.01

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True, eq=False)
class ImageStack:
    """One camera's captures of a sequence, loaded and checked.

    Attributes
    ----------
    paths : tuple of Path
        In the sequence's order.
    images : tuple of ndarray of shape (H, W), uint8 or uint16
        One size, one dtype.
    source : str
        What the user gave (the glob or the list file), for messages.
    warnings : tuple of str
        Problems that still leave a result (saturation).
    """

    paths: tuple[Path, ...]
    images: tuple[np.ndarray, ...]
    source: str
    warnings: tuple[str, ...] = ()

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        h, w = self.images[0].shape
        return w, h

    @property
    def bit_depth(self) -> int:
        return 8 * self.images[0].dtype.itemsize


def image_paths(
    images: str | Sequence[str] | None = None, *, list_file: str | os.PathLike | None = None
) -> tuple[list[Path], str]:
    """The image files of one capture, and how to name them in messages.

    Parameters
    ----------
    images : str or sequence of str, optional
        Glob pattern(s), or the file names a shell expanded from one; the files are taken
        in natural order (``im2`` before ``im10``).
    list_file : path, optional
        Instead of ``images``: a text file with one image path per line, in capture order;
        relative paths are relative to the list file's folder; blank lines and lines
        starting with ``#`` are skipped.

    Returns
    -------
    paths : list of Path
    source : str
        The glob(s) or the list file.

    Raises
    ------
    InputError
        No file matches; the list file is missing, lists nothing, or lists a missing
        file (with its line).
    """
    if (images is None) == (list_file is None):
        raise ValueError("give either images (globs) or list_file")
    if list_file is not None:
        return _listed(Path(list_file)), str(list_file)
    patterns = [images] if isinstance(images, str | os.PathLike) else [str(p) for p in images]
    source = " ".join(str(p) for p in patterns)
    found = {p for pattern in patterns for p in expand_glob(pattern)}
    if not found:
        raise InputError(source, "no files match")
    return sorted(found, key=lambda p: natural_key(str(p))), source


def _listed(list_file: Path) -> list[Path]:
    try:
        text = list_file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(str(list_file), "no such file") from None
    except UnicodeDecodeError:
        raise InputError(str(list_file), "not a text file (not UTF-8)") from None
    except OSError as exc:
        raise InputError(str(list_file), f"cannot be read ({exc.strerror or exc})") from None
    paths = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        entry = line.strip()
        if not entry or entry.startswith("#"):
            continue
        path = Path(os.path.expanduser(entry))
        if not path.is_absolute():
            path = list_file.parent / path
        if not path.is_file():
            raise InputError(str(list_file), f"line {lineno}: {path}: no such file")
        paths.append(path)
    if not paths:
        raise InputError(str(list_file), "lists no image file")
    return paths


def load_stack(
    paths: Sequence[Path],
    sequence: PatternSequence,
    *,
    source: str,
    sequence_source: str = "the sequence",
    progress: Progress | None = None,
) -> ImageStack:
    """Load one camera's images of a sequence and check them (see the module's rules).

    Parameters
    ----------
    paths : sequence of Path
        In the sequence's order.
    sequence : PatternSequence
    source : str
        The glob or list file the paths came from, named in the count error.
    sequence_source : str
        The sequence file, named in the count error.
    progress : callable, optional
        ``progress(step, done, total)`` after each image.

    Raises
    ------
    InputError
        The count differs from the sequence's frames (both given); a file is unreadable;
        sizes or bit depths differ (naming the file and both); a frame is dark.
    """
    paths = [Path(p) for p in paths]
    n_frames = len(sequence.frames)
    if len(paths) != n_frames:
        named = f" ({sequence.name})" if sequence.name else ""
        raise InputError(
            source,
            f"{len(paths)} image(s) but {sequence_source} has {n_frames} frames{named}; "
            "give exactly one image per frame",
        )
    images: list[np.ndarray] = []
    for i, path in enumerate(paths):
        image = load_gray(path)
        if images:
            _check_like_first(image, path, images[0], paths[0])
        images.append(image)
        if progress is not None:
            progress("loading images", i + 1, len(paths))
    warnings = _check_exposure(images, paths, sequence, source)
    return ImageStack(tuple(paths), tuple(images), source, tuple(warnings))


def _check_like_first(image: np.ndarray, path: Path, first: np.ndarray, first_path: Path) -> None:
    if image.shape != first.shape:
        (h, w), (h0, w0) = image.shape, first.shape
        raise InputError(
            str(path),
            f"is {w}x{h} but {first_path.name} is {w0}x{h0}; all frames of a capture need one size",
        )
    if image.dtype != first.dtype:
        bits, bits0 = 8 * image.dtype.itemsize, 8 * first.dtype.itemsize
        raise InputError(
            str(path),
            f"is {bits}-bit but {first_path.name} is {bits0}-bit; all frames of a capture need "
            "one bit depth",
        )


def _check_exposure(
    images: list[np.ndarray], paths: list[Path], sequence: PatternSequence, source: str
) -> list[str]:
    full = np.iinfo(images[0].dtype).max
    dark_level = DARK_LEVEL * full / 255.0
    n_pixels = images[0].size
    hint = ""
    if images[0].dtype == np.uint16:
        hint = (
            " (16-bit images are read with full scale 65535: 12-bit data stored as such look dark)"
        )

    def lit(image: np.ndarray) -> bool:
        return np.count_nonzero(image > dark_level) >= LIT_FRACTION * n_pixels

    if not any(lit(image) for image in images):
        raise InputError(
            source,
            f"every frame is dark (fewer than {LIT_FRACTION:.1%} of the pixels above grey level "
            f"{DARK_LEVEL}): the projector was off or the exposure far too short{hint}",
        )
    for i, frame in enumerate(sequence.frames):
        if frame.role in ("white", "phase") and not lit(images[i]):
            what = (
                "white"
                if frame.role == "white"
                else (f"phase step {frame.step} of {frame.steps}, {frame.direction}")
            )
            raise InputError(
                str(paths[i]),
                f"is dark but is frame {i + 1} of the sequence ({what}): fewer than "
                f"{LIT_FRACTION:.1%} of the pixels above grey level {DARK_LEVEL}; the projector "
                f"was off or the images are not in the sequence's order{hint}",
            )
    white, black = sequence.index_of("white"), sequence.index_of("black")
    if white is not None and black is not None:
        if not lit(cv2.subtract(images[white], images[black])):
            raise InputError(
                str(paths[white]),
                f"the white frame (frame {white + 1}) is no brighter than the black frame "
                f"{paths[black].name} (frame {black + 1}): fewer than {LIT_FRACTION:.1%} of the "
                f"pixels more than {DARK_LEVEL} grey levels above it; the projector was off or "
                "the images are not in the sequence's order",
            )
    return _saturation_warnings(images, paths, sequence, full)


def _saturation_warnings(
    images: list[np.ndarray], paths: list[Path], sequence: PatternSequence, full: int
) -> list[str]:
    phase = [i for i, f in enumerate(sequence.frames) if f.role == "phase"]
    if not phase:
        return []
    counts = {i: np.count_nonzero(images[i] >= full) for i in phase}
    worst = max(phase, key=lambda i: counts[i])
    n_pixels = images[0].size
    if counts[worst] <= SATURATED_WARN_FRACTION * n_pixels:
        return []
    clipped = np.zeros(images[0].shape, bool)
    for i in phase:
        clipped |= images[i] >= full
    over = sum(c > SATURATED_WARN_FRACTION * n_pixels for c in counts.values())
    return [
        f"{paths[worst]}: {counts[worst] / n_pixels:.1%} of the pixels saturated (grey level "
        f"{full}); {over} of {len(phase)} phase frames over {SATURATED_WARN_FRACTION:.0%}, "
        f"{np.count_nonzero(clipped) / n_pixels:.1%} of the image left invalid: lower the "
        "exposure or the projector's brightness"
    ]


@dataclass(frozen=True, eq=False)
class DecodeResult:
    """What :func:`decode_files` decoded and wrote.

    Attributes
    ----------
    maps : DecodedMaps
    stack : ImageStack
    sequence : PatternSequence
    sequence_path : Path
    output : Path
        The ``maps.npz`` written.
    seconds : float
        Loading, decoding and writing.
    """

    maps: DecodedMaps
    stack: ImageStack
    sequence: PatternSequence
    sequence_path: Path
    output: Path
    seconds: float
    stripe_edges: bool = False

    @property
    def plausibility(self) -> Plausibility:
        """The capture's consistency figures (see :func:`checked_decoding`)."""
        return plausibility(self.maps, self.stack.images, self.sequence)

    @property
    def warnings(self) -> tuple[str, ...]:
        return self.stack.warnings

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: counts, sizes, valid pixels, seconds, warnings."""
        n_valid = int(np.count_nonzero(self.maps.valid))
        return {
            "output": str(self.output),
            "sequence": str(self.sequence_path),
            "sequence_name": self.sequence.name,
            "n_images": len(self.stack.paths),
            "images": describe_files(self.stack.paths),
            "image_size": list(self.stack.image_size),
            "bit_depth": self.stack.bit_depth,
            "n_valid": n_valid,
            "valid_fraction": n_valid / self.maps.valid.size,
            "plausibility": _finite(self.plausibility.fraction),
            "phase_residual": _finite(self.plausibility.phase_residual),
            "stripe_edges": self.stripe_edges,
            "seconds": self.seconds,
            "warnings": list(self.warnings),
        }


def decode_files(
    sequence_path: str | os.PathLike,
    images: str | Sequence[str] | None,
    output: str | os.PathLike,
    *,
    list_file: str | os.PathLike | None = None,
    progress: Progress | None = None,
    stripe_edges: bool = True,
) -> DecodeResult:
    """Decode one camera's captures to projector coordinates and write ``maps.npz``.

    Parameters
    ----------
    sequence_path : path
        The ``probescan.pattern_sequence`` JSON file the images were captured with.
    images : str or sequence of str, or None
        Glob(s) of the images (natural order); ``None`` with ``list_file``.
    output : path
        The ``.npz`` file to write (see :func:`save_maps`).
    list_file : path, optional
        The images in order, one per line (see :func:`image_paths`).
    progress : callable, optional
        ``progress(step, done, total)``.
    stripe_edges : bool
        Directions coded by Gray frames alone get the sub-pixel coordinate of their
        stripe edges (see :func:`probescan.structured_light.decode.decode`); False keeps
        the integer stripe centres (OpenCV's ``getProjPixel``).

    Raises
    ------
    InputError
        A bad sequence file, images that do not fit it (see :func:`load_stack`), no
        pixel decoded, codes that do not look like a projection (see
        :func:`checked_decoding`), an output that is one of the inputs or cannot be
        written.
    """
    start = time.perf_counter()
    sequence_path, output = Path(sequence_path), Path(output)
    sequence = read_sequence(sequence_path)
    paths, source = image_paths(images, list_file=list_file)
    inputs = [sequence_path, *paths, *([list_file] if list_file is not None else [])]
    refuse_output_among_inputs(output, inputs)
    stack = load_stack(
        paths, sequence, source=source, sequence_source=str(sequence_path), progress=progress
    )
    maps = decode(
        stack.images, sequence, names=[str(p) for p in stack.paths], stripe_edges=stripe_edges
    )
    stack = checked_decoding(maps, stack, sequence, str(sequence_path))
    info = {
        "format": MAPS_FORMAT,
        "version": MAPS_VERSION,
        "sequence": sequence.to_dict(),
        "images": [str(p) for p in stack.paths],
        "image_size": list(stack.image_size),
        "bit_depth": stack.bit_depth,
        "stripe_edges": stripe_edges,
    }
    save_maps(output, maps, info)
    return DecodeResult(
        maps, stack, sequence, sequence_path, output, time.perf_counter() - start, stripe_edges
    )


def checked_decoding(
    maps: DecodedMaps, stack: ImageStack, sequence: PatternSequence, sequence_source: str
) -> ImageStack:
    """Refuse maps that decode nothing or do not look like a projection; the stack with a
    warning added where they look doubtful (see the module's rules).

    Raises
    ------
    InputError
        Naming the images (their glob or list file) and giving the figures.
    """
    if not maps.valid.any():
        raise InputError(
            stack.source,
            "no pixel could be decoded (bit contrast, shadow contrast or modulation below the "
            f"thresholds everywhere): are these the images of {sequence_source}, in its order?",
        )
    figure = plausibility(maps, stack.images, sequence)
    if figure.verdict == "refuse":
        raise InputError(
            stack.source,
            f"the images do not decode as a projection of {sequence_source}: only "
            f"{figure.describe()}; are they this sequence's images, in its order (not "
            "reversed, not the Gray frames first, not noise)?",
        )
    if figure.verdict == "warn":
        warning = (
            f"{stack.source}: the decoded codes jump between neighbours more than a capture "
            f"of {sequence_source} should: {figure.describe()}; check the frames' order"
        )
        return replace(stack, warnings=(*stack.warnings, warning))
    return stack


def _finite(value: float) -> float | None:
    return value if np.isfinite(value) else None


def save_maps(path: str | os.PathLike, maps: DecodedMaps, info: dict[str, Any]) -> None:
    """Write decoded maps as an uncompressed ``.npz`` (fast; NumPy reads it without pickle).

    Arrays :data:`MAP_NAMES` (H, W) as in :class:`DecodedMaps` (``u``, ``v`` float32
    projector pixels, NaN where unknown), and ``info``: a 0-d string array holding JSON
    (format ``probescan.decoded_maps``, version, the sequence, the image files).

    Raises
    ------
    InputError
        The file cannot be written.
    """
    path = Path(path)
    arrays = {name: getattr(maps, name) for name in MAP_NAMES}
    arrays["info"] = np.array(json.dumps(info, allow_nan=False))
    write_atomic(path, lambda file: np.savez(file, **arrays))
