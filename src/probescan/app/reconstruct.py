"""The reconstruction workflow: a rig, a sequence and both cameras' images in, a PLY out.

Each camera's images are loaded and checked as :mod:`probescan.app.decode` does (count
against the sequence, one size and bit depth, readability, dark frames as errors,
saturation as warnings), their size is checked against the rig's cameras, both are
decoded, then :func:`probescan.structured_light.reconstruct.reconstruct` matches,
triangulates and filters, and the cloud is written as PLY (:mod:`probescan.io.ply`).
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from probescan.app.decode import ImageStack, checked_decoding, image_paths, load_stack
from probescan.app.images import describe_files, refuse_output_among_inputs
from probescan.camera.model import StereoRig
from probescan.errors import EstimationError, InputError
from probescan.io.opencv_yaml import import_opencv
from probescan.io.ply import write_ply
from probescan.io.rig import read_rig
from probescan.io.sequence import read_sequence
from probescan.structured_light.decode import DecodedMaps, decode
from probescan.structured_light.reconstruct import OUTLIER_FILTERS, Reconstruction, reconstruct
from probescan.structured_light.sequence import PatternSequence

Progress = Callable[[str, int, int], None]
OUTLIER_FILTER_CHOICES = OUTLIER_FILTERS
"""The choices of ``outlier_filter`` (those of the reconstruction), for the CLI."""


@dataclass(frozen=True, eq=False)
class ReconstructResult:
    """What :func:`reconstruct_files` made, and how long each step took.

    Attributes
    ----------
    reconstruction : Reconstruction
        The cloud, the median epipolar error, the filters' counts and the warnings.
    output : Path
        The PLY written.
    rig_path : Path
    sequence : PatternSequence
    left, right : ImageStack
        The images as loaded (paths, size, bit depth, their own warnings).
    seconds : dict of str to float
        ``load``, ``decode`` (both cameras), ``match`` (with the epipolar check),
        ``triangulate``, ``filter``, ``write``.
    """

    reconstruction: Reconstruction
    output: Path
    rig_path: Path
    sequence: PatternSequence
    left: ImageStack
    right: ImageStack
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def warnings(self) -> tuple[str, ...]:
        """The images' warnings (saturation), then the reconstruction's (calibration)."""
        return (
            tuple(f"left: {w}" for w in self.left.warnings)
            + tuple(f"right: {w}" for w in self.right.warnings)
            + tuple(w.message for w in self.reconstruction.warnings)
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: ``n_points``, ``median_epipolar_px``, the seconds, warnings."""
        r = self.reconstruction
        s = self.seconds
        return {
            "output": str(self.output),
            "n_points": len(r.cloud),
            "median_epipolar_px": r.median_epipolar_px,
            "mode": r.mode,
            "n_matches": r.n_matches,
            "outlier_filter": r.outlier_filter,
            "removed": dict(r.removed),
            "load_s": s["load"],
            "decode_s": s["decode"],
            "match_s": s["match"],
            "triangulate_s": s["triangulate"],
            "filter_s": s["filter"],
            "write_s": s["write"],
            "total_s": sum(s.values()),
            "rig": str(self.rig_path),
            "sequence_name": self.sequence.name,
            "left_images": describe_files(self.left.paths),
            "right_images": describe_files(self.right.paths),
            "image_size": [list(self.left.image_size), list(self.right.image_size)],
            "warnings": list(self.warnings),
            "warning_codes": [w.code for w in r.warnings],
        }


def load_any_rig(
    path: str | os.PathLike,
    image_sizes: tuple[tuple[int, int], tuple[int, int]] | None = None,
) -> StereoRig:
    """A rig from a ``probescan.stereo_rig`` JSON file or an OpenCV FileStorage YAML file.

    ``image_sizes``, the (width, height) of the left and right images, complete a YAML
    file that holds no image size; a file that holds one is checked against the images
    by the caller.

    Raises
    ------
    InputError
        As :func:`probescan.io.rig.read_rig` or :func:`~probescan.io.opencv_yaml.import_opencv`.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            yaml = f.read(16).lstrip().startswith(b"%YAML")
    except OSError:
        yaml = False  # read_rig words the file system's error
    if yaml:
        return import_opencv([path], default_image_sizes=image_sizes).rig
    return read_rig(path).rig


def reconstruct_files(
    rig_path: str | os.PathLike,
    sequence_path_or_sequence: str | os.PathLike | PatternSequence,
    left_glob: str | Sequence[str],
    right_glob: str | Sequence[str],
    out_ply: str | os.PathLike,
    *,
    progress: Progress | None = None,
    mode: str = "auto",
    ascii: bool = False,
    double: bool = False,
    outlier_filter: str = "auto",
    stripe_edges: bool = True,
) -> ReconstructResult:
    """Reconstruct a scan from files and write its cloud as PLY.

    Parameters
    ----------
    rig_path : path
        ``probescan.stereo_rig`` JSON, or OpenCV FileStorage YAML (imported as
        ``probescan rig import-opencv`` does).
    sequence_path_or_sequence : path or PatternSequence
        The sequence the images were captured with.
    left_glob, right_glob : str or sequence of str
        Each camera's images in natural order (``im2`` before ``im10``), one per frame.
    out_ply : path
    progress : callable, optional
        ``progress(step, done, total)``: loading each image, then ``decoding``,
        ``reconstructing`` and ``writing``.
    mode : str
        The matcher (see :func:`~probescan.structured_light.reconstruct.reconstruct`).
    ascii, double : bool
        PLY options (see :func:`~probescan.io.ply.write_ply`).
    outlier_filter : {"auto", "grid", "spacing", "off"}
        See :func:`~probescan.structured_light.reconstruct.reconstruct`.
    stripe_edges : bool
        Gray-only directions decoded to the sub-pixel coordinate of their stripe edges
        (a cloud not quantised to projector pixels); False: integer codes, matched by
        their centroids.

    Returns
    -------
    ReconstructResult

    Raises
    ------
    InputError
        A bad rig or sequence file; images that do not fit the sequence (see
        :func:`probescan.app.decode.load_stack`) or the rig's camera sizes; the same
        images for both cameras; no pixel decoded in a camera, or codes that do not
        look like a projection; an output that is one of the inputs or cannot be
        written.
    EstimationError
        Nothing to match (no pixel decoded in both cameras), no match, or no point left
        after the filters (the message names the step); nothing is written then.
    """
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    rig_path = Path(rig_path)
    if isinstance(sequence_path_or_sequence, PatternSequence):
        sequence, sequence_source = sequence_path_or_sequence, "the sequence"
    else:
        sequence = read_sequence(sequence_path_or_sequence)
        sequence_source = str(sequence_path_or_sequence)
    found = [image_paths(glob) for glob in (left_glob, right_glob)]
    inputs = [rig_path, *found[0][0], *found[1][0]]
    if not isinstance(sequence_path_or_sequence, PatternSequence):
        inputs.append(Path(sequence_path_or_sequence))
    refuse_output_among_inputs(out_ply, inputs)
    _refuse_one_camera_twice(found[0], found[1])
    stacks = []
    for which, (paths, source) in zip(("left", "right"), found, strict=True):

        def step(name: str, done: int, total: int, which: str = which) -> None:
            if progress is not None:
                progress(f"{name} ({which})", done, total)

        stacks.append(
            load_stack(
                paths, sequence, source=source, sequence_source=sequence_source, progress=step
            )
        )
    _refuse_identical_stacks(stacks[0], stacks[1])
    # after the images: an OpenCV file without an image size takes theirs
    rig = load_any_rig(rig_path, (stacks[0].image_size, stacks[1].image_size))
    for which, stack, cam in (("left", stacks[0], rig.left), ("right", stacks[1], rig.right)):
        if stack.image_size != cam.image_size:
            (w, h), (cw, ch) = stack.image_size, cam.image_size
            raise InputError(
                str(stack.paths[0]),
                f"is {w}x{h} but the {which} camera of {rig_path} is {cw}x{ch}: "
                "images and rig do not belong together",
            )
    seconds["load"] = time.perf_counter() - start

    start = time.perf_counter()
    maps = []
    for i, stack in enumerate(stacks):
        maps.append(_decoded(stack, sequence, progress, i, stripe_edges))
        stacks[i] = checked_decoding(maps[-1], stack, sequence, sequence_source)
    seconds["decode"] = time.perf_counter() - start

    if progress is not None:
        progress("reconstructing", 0, 1)
    # the warnings come back in the result (the CLI prints them once)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = reconstruct(maps[0], maps[1], rig, mode=mode, outlier_filter=outlier_filter)
    t = result.timings_s
    seconds["match"] = t.get("smoothing", 0.0) + t["matching"] + t["epipolar"]
    seconds["triangulate"] = t["triangulating"]
    seconds["filter"] = t["filtering"]

    empty = [w.message for w in result.warnings if w.code == "empty"]
    if empty:  # never an empty cloud written
        raise EstimationError(empty[0])
    start = time.perf_counter()
    if progress is not None:
        progress("writing", 0, 1)
    comments = (f"rig {rig_path}", f"sequence {sequence.name}", f"mode {result.mode}")
    write_ply(out_ply, result.cloud, ascii=ascii, double=double, comments=comments)
    seconds["write"] = time.perf_counter() - start
    return ReconstructResult(
        result, Path(out_ply), rig_path, sequence, stacks[0], stacks[1], seconds
    )


def _refuse_one_camera_twice(left: tuple[list[Path], str], right: tuple[list[Path], str]) -> None:
    """The same files given for both cameras (by any path resolving to them)."""
    shared = {p.resolve() for p in left[0]} & {p.resolve() for p in right[0]}
    if shared:
        raise InputError(
            right[1],
            f"{len(shared)} of these images are also given for the left camera "
            f"({sorted(shared)[0].name}...): one camera's images twice, not a stereo pair",
        )


def _refuse_identical_stacks(left: ImageStack, right: ImageStack) -> None:
    """Both cameras' images the same pixels (copies of one camera's files)."""
    if left.image_size == right.image_size and all(
        np.array_equal(a, b) for a, b in zip(left.images, right.images, strict=True)
    ):
        raise InputError(
            right.source,
            f"the images are those of the left camera ({left.source}), pixel for pixel: one "
            "camera's images twice, not a stereo pair",
        )


def _decoded(
    stack: ImageStack,
    sequence: PatternSequence,
    progress: Progress | None,
    index: int,
    stripe_edges: bool,
) -> DecodedMaps:
    if progress is not None:
        progress("decoding", index, 2)
    names = [str(p) for p in stack.paths]
    return decode(stack.images, sequence, names=names, stripe_edges=stripe_edges)
