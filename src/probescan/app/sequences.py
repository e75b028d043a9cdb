"""Pattern sequences by preset name, and what the commands report about one.

The files are :mod:`probescan.io.sequence`.
"""

from __future__ import annotations

from typing import Any

from probescan.errors import InputError
from probescan.structured_light.frames import PhaseFrame
from probescan.structured_light.presets import (
    complementary_graycode,
    opencv_graycode,
    phase_shift_graycode,
)
from probescan.structured_light.sequence import PatternSequence

PRESETS = ("phase-shift-graycode", "opencv-graycode", "complementary-graycode")
"""Names of the sequences :func:`build_sequence` makes (``phase-shift-graycode`` is ours)."""

_BUILDERS = dict(
    zip(PRESETS, (phase_shift_graycode, opencv_graycode, complementary_graycode), strict=True)
)


def build_sequence(preset: str, **params: Any) -> PatternSequence:
    """A preset sequence by name, with its parameters.

    Parameters
    ----------
    preset : {"phase-shift-graycode", "opencv-graycode", "complementary-graycode"}
        probescan's default (``width, height, steps, period_px, directions``), OpenCV's
        ``GrayCodePattern`` (``width, height``) or SLMaster's complementary Gray code
        (``steps, gray_images, direction, width, height, period_px``); see
        ``docs/sequences.md``.
    **params
        The preset's keyword arguments; ``None`` values take the preset's default.

    Raises
    ------
    InputError
        An unknown preset, or parameters that do not make a sequence, a fringe period
        wider than the projector among them (source ``"pattern sequence"``, the problem
        names the parameter).
    """
    params = {key: value for key, value in params.items() if value is not None}
    if preset not in _BUILDERS:
        raise InputError(
            "preset", f"unknown sequence {preset!r}; expected one of {', '.join(PRESETS)}"
        )
    sequence = _BUILDERS[preset](**params)
    _check_periods(sequence)
    return sequence


def _check_periods(sequence: PatternSequence) -> None:
    """A fringe period wider than the extent it codes leaves less than one fringe across
    the projector: the phase then measures almost nothing, so such a preset is refused."""
    width, height = sequence.projector_size
    for frame in sequence.frames:
        if isinstance(frame, PhaseFrame):
            extent = width if frame.direction == "columns" else height
            if frame.period_px > extent:
                raise InputError(
                    "pattern sequence",
                    f"period_px {frame.period_px:g} is wider than the projector's {extent} px "
                    f"{frame.direction}: at most {extent}",
                )


def sequence_summary(sequence: PatternSequence) -> dict[str, Any]:
    """What the commands report about a sequence.

    Returns
    -------
    dict
        ``name``, ``projector_size`` [w, h], ``n_frames``, ``white``/``black`` (whether
        present) and per coded direction (``columns``, ``rows``): ``gray_bits``,
        ``stripe_px``, ``inverse_frames``, ``phase_steps``, ``period_px``,
        ``complementary``.
    """
    directions = {}
    for direction in sequence.directions:
        code = sequence.code(direction)
        directions[direction] = {
            "gray_bits": code.bits,
            "stripe_px": code.stripe_px,
            "inverse_frames": sum(j is not None for j in code.gray_inverse),
            "phase_steps": len(code.phase),
            "period_px": code.period_px,
            "complementary": code.complementary,
        }
    return {
        "name": sequence.name,
        "projector_size": list(sequence.projector_size),
        "n_frames": len(sequence.frames),
        "white": sequence.index_of("white") is not None,
        "black": sequence.index_of("black") is not None,
        "directions": directions,
    }
