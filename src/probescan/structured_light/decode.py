"""Per-camera decoding: captured images of a pattern sequence to projector coordinates.

Every camera pixel gets the projector column ``u`` and row ``v`` it sees, as float
projector pixels (pixel centres at integers, see docs/sequences.md), with a validity mask
and per-pixel quality. Gray bits are thresholded per pixel (against the inverse frame
where the sequence has one, else the white/black midpoint, else the mean of the phase
frames); phase is the N-step least-squares estimate; the complementary Gray code removes
the fringe-order jumps at period edges. A direction coded by Gray frames alone gives
integer stripes, or with ``stripe_edges`` a sub-pixel coordinate interpolated between
the stripe edges located on each camera line (:mod:`.stripes`).

The arithmetic runs on whole images with OpenCV's vectorised kernels, in 8 or 16-bit
integers where that is exact (bit decisions, contrasts) and float32 elsewhere.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.errors import InputError
from probescan.structured_light.fringes import (
    gray_stripes,
    order_ignores_bit,
    phase_mean_threshold,
    unwrap,
    weakest_bit,
    wrapped_phase,
)
from probescan.structured_light.sequence import DirectionCode, PatternSequence
from probescan.structured_light.stripes import edge_coordinates


@dataclass(frozen=True)
class DecodedMaps:
    """Projector coordinates and quality of every pixel of one camera.

    All arrays have the camera image's shape (H, W). Grey levels are those of the images
    (0-255 or 0-65535).

    Attributes
    ----------
    u, v : ndarray (H, W), float32, projector pixels
        Projector column and row seen by each pixel; NaN where not decoded or where the
        sequence does not code that direction. Pure Gray codes give the integer stripe
        centre (sub-pixel values with ``stripe_edges``); phase shift gives sub-pixel
        values.
    valid : ndarray (H, W), bool
        Every direction of the sequence decoded and every quality test passed.
    modulation : ndarray (H, W), float32, grey levels
        Fringe amplitude: ``B`` of the phase fit ``A + B cos(...)`` (the smaller over the
        directions); for a sequence without phase frames, half the bit contrast.
    intensity : ndarray (H, W), float32, grey levels
        The white frame, else the mean of the phase frames, else the mean of all frames.
    shadow_contrast : ndarray (H, W), float32, grey levels
        White minus black (clipped at 0); NaN where the sequence lacks either frame.
    bit_contrast : ndarray (H, W), float32, grey levels
        Smallest ``|I - I_inverse|`` over the Gray bits (``2 |I - threshold|`` for bits
        without an inverse frame); NaN for a sequence without Gray frames.
    saturated : ndarray (H, W), bool
        Full scale reached in a phase frame or in the white frame.
    """

    u: np.ndarray
    v: np.ndarray
    valid: np.ndarray
    modulation: np.ndarray
    intensity: np.ndarray
    shadow_contrast: np.ndarray
    bit_contrast: np.ndarray
    saturated: np.ndarray


def decode(
    images: Sequence[np.ndarray],
    sequence: PatternSequence,
    *,
    names: Sequence[str] | None = None,
    min_bit_contrast: float = 5.0,
    min_shadow_contrast: float = 10.0,
    min_modulation: float = 3.0,
    reject_saturated: bool = True,
    stripe_edges: bool = False,
) -> DecodedMaps:
    """Decode one camera's captures of a sequence to projector coordinates.

    Parameters
    ----------
    images : sequence of ndarray of shape (H, W), uint8 or uint16
        One image per frame, in the sequence's order; all of one size and dtype. They
        are not modified.
    sequence : PatternSequence
    names : sequence of str, optional
        The images' file names, used in error messages.
    min_bit_contrast : float, 8-bit grey levels
        A pixel is invalid where a Gray bit's contrast (see ``DecodedMaps.bit_contrast``)
        is below this. OpenCV's ``whiteThreshold`` (default 5) is the same test.
    min_shadow_contrast : float, 8-bit grey levels
        Invalid where white minus black is at most this (only with both frames).
        OpenCV's ``blackThreshold`` (default 40) is the same test.
    min_modulation : float, 8-bit grey levels
        Invalid where the phase fit's amplitude ``B`` is below this.
    reject_saturated : bool
        Invalid where any phase frame reaches full scale (clipped fringes bias the phase).
    stripe_edges : bool
        Directions coded by Gray frames alone: the coordinate interpolated between the
        sub-pixel stripe edges around each pixel on its camera line (rows for columns,
        columns for rows; :func:`~.stripes.edge_coordinates`) instead of the integer
        stripe centre; pixels without two consistent edges around them are invalid.

    The three thresholds are in 8-bit grey levels; for 16-bit images they are scaled by
    257 (65535 / 255).

    Returns
    -------
    DecodedMaps

    Raises
    ------
    InputError
        The number of images differs from the sequence's frames, or the images are not
        2-D arrays of one size and one dtype (uint8 or uint16); the message names the
        image at fault.

    Examples
    --------
    A camera that sees the projector at 0.9 of its pixel pitch, offset by (2.3, 1.7)
    projector pixels, decodes those coordinates to a few thousandths of a pixel:

    >>> import numpy as np
    >>> from probescan.structured_light import decode, frame_intensity, phase_shift_graycode
    >>> sequence = phase_shift_graycode(64, 48, period_px=8.0)
    >>> len(sequence.frames)
    26
    >>> y, x = np.mgrid[0:40, 0:60].astype(float)
    >>> u, v = 0.9 * x + 2.3, 0.9 * y + 1.7
    >>> images = [np.uint8(np.rint(30 + 200 * frame_intensity(f, u, v))) for f in sequence.frames]
    >>> maps = decode(images, sequence)
    >>> error_px = max(np.abs(maps.u - u).max(), np.abs(maps.v - v).max())
    >>> bool(maps.valid.all()), bool(error_px < 0.01)
    (True, True)
    """
    images = _checked_images(images, sequence, names)
    dtype = images[0].dtype
    full = np.iinfo(dtype).max
    scale = full / 255.0
    shape = images[0].shape
    white_i, black_i = sequence.index_of("white"), sequence.index_of("black")
    white = images[white_i] if white_i is not None else None
    black = images[black_i] if black_i is not None else None

    valid = np.ones(shape, bool)
    shadow = None
    if white is not None and black is not None:
        shadow = cv2.subtract(white, black)  # clipped at 0
        # integer contrast c > t exactly when c > floor(t)
        valid &= shadow > dtype.type(_level(math.floor(min_shadow_contrast * scale), full))

    saturated_phase = np.zeros(shape, bool)
    coords: dict[str, np.ndarray] = {}
    amplitudes, phase_means = [], []
    pair_min = thr_min = midpoint = None
    for direction in sequence.directions:
        code = sequence.code(direction)
        wrapped = stripe = None
        if code.phase:
            wrapped, amplitude, total = wrapped_phase(images, code)
            valid &= amplitude >= np.float32(min_modulation * scale)
            amplitudes.append(amplitude)
            phase_means.append(total / np.float32(len(code.phase)))
            saturated_phase |= _maximum([images[i] for i in code.phase]) >= full
        if code.gray:
            threshold = None
            if not all(j is not None for j in code.gray_inverse):
                if midpoint is None and white is not None and black is not None:
                    midpoint = (cv2.add(white, black, dtype=cv2.CV_32S) >> 1).astype(dtype)
                threshold = midpoint
                if threshold is None:
                    threshold = phase_mean_threshold(images, sequence, code, dtype)
            stripe, pair, thr, second = gray_stripes(images, code, threshold)
            pair_min = _smallest([a for a in (pair_min, pair) if a is not None])
            thr_min = _smallest([a for a in (thr_min, thr) if a is not None])
            if stripe_edges and not code.phase and second is not None:
                valid &= second >= np.float32(min_bit_contrast * scale)  # one weak bit
            elif code.complementary and second is not None:
                valid &= _order_known(images, code, threshold, stripe, wrapped, pair, thr,
                                      second, min_bit_contrast * scale, full)  # fmt: skip
            else:
                valid &= _bits_pass(pair, thr, min_bit_contrast * scale, full)
            stripes = math.ceil(code.extent_px / code.stripe_px - 1e-9)
            if stripes < 2**code.bits:
                valid &= stripe < stripes
        if stripe_edges and wrapped is None:
            # the edges interpolate D = I - threshold: the exact threshold, not its floor
            exact = None if threshold is None else _exact_threshold(images, sequence, code)
            coord = edge_coordinates(images, code, exact, stripe, valid)
            valid &= np.isfinite(coord)
        else:
            coord = unwrap(code, stripe, wrapped)
        if wrapped is not None:
            valid &= coord >= np.float32(-0.5)
            valid &= coord < np.float32(code.extent_px - 0.5)
        coords[direction] = coord

    saturated = saturated_phase.copy()
    if white is not None:
        saturated |= white >= full
    if reject_saturated:
        valid &= ~saturated_phase
    invalid = (~valid).view(np.uint8)
    nan = np.full(shape, np.nan, np.float32)
    for coord in coords.values():
        cv2.copyTo(nan, invalid, coord)  # NaN where invalid, in place

    bit_contrast = _bit_contrast(pair_min, thr_min)
    modulation = _smallest(amplitudes)
    if modulation is None and bit_contrast is not None:
        modulation = np.float32(0.5) * bit_contrast
    if white is not None:
        intensity = white.astype(np.float32)
    elif phase_means:
        intensity = sum(phase_means[1:], phase_means[0]) / np.float32(len(phase_means))
    else:
        intensity = _mean(images)

    def _or_nan(array: np.ndarray | None) -> np.ndarray:
        return nan.copy() if array is None else array

    return DecodedMaps(
        u=_or_nan(coords.get("columns")),
        v=_or_nan(coords.get("rows")),
        valid=valid,
        modulation=_or_nan(modulation),
        intensity=intensity,
        shadow_contrast=_or_nan(None if shadow is None else shadow.astype(np.float32)),
        bit_contrast=_or_nan(bit_contrast),
        saturated=saturated,
    )


def _checked_images(
    images: Sequence[np.ndarray], sequence: PatternSequence, names: Sequence[str] | None
) -> list[np.ndarray]:
    images = list(images)
    label = (lambda i: str(names[i])) if names is not None else (lambda i: f"image {i}")
    if len(images) != len(sequence.frames):
        raise InputError(
            "images",
            f"{len(images)} images for a sequence of {len(sequence.frames)} frames"
            + (f" ({sequence.name})" if sequence.name else ""),
        )
    first = None
    for i, image in enumerate(images):
        if not isinstance(image, np.ndarray) or image.ndim != 2:
            shape = getattr(image, "shape", None)
            raise InputError(label(i), f"expected a 2-D grey image, got shape {shape}")
        if image.dtype not in (np.uint8, np.uint16):
            raise InputError(label(i), f"has {image.dtype} pixels; expected 8 or 16-bit")
        if first is None:
            first = image
        elif image.shape != first.shape:
            raise InputError(
                label(i),
                f"is {image.shape[1]}x{image.shape[0]}, the first image is "
                f"{first.shape[1]}x{first.shape[0]}",
            )
        elif image.dtype != first.dtype:
            raise InputError(
                label(i), f"is {image.dtype}, the first image is {first.dtype} (mixed bit depths)"
            )
    # OpenCV's kernels want C-contiguous arrays; views of other layouts are copied once.
    return [np.ascontiguousarray(image) for image in images]


def _exact_threshold(
    images: list[np.ndarray], sequence: PatternSequence, code: DirectionCode
) -> np.ndarray:
    """The bits' threshold as a float32 image: (white + black) / 2 where the sequence has
    both, else the mean of the phase frames (this direction's, else all), as decoding
    thresholds them before taking the floor."""
    white, black = sequence.index_of("white"), sequence.index_of("black")
    if white is not None and black is not None:
        return cv2.add(images[white], images[black], dtype=cv2.CV_32F) * np.float32(0.5)
    indices = list(code.phase) or [i for d in sequence.directions for i in sequence.code(d).phase]
    return _mean([images[i] for i in indices])


def _bit_contrast(pair_min: np.ndarray | None, thr_min: np.ndarray | None) -> np.ndarray | None:
    """Smallest bit contrast in grey levels (float32): pairs as they are, thresholds doubled."""
    contrast = None if pair_min is None else pair_min.astype(np.float32)
    if thr_min is not None:
        doubled = thr_min.astype(np.float32) * np.float32(2.0)
        contrast = doubled if contrast is None else np.minimum(contrast, doubled)
    return contrast


def _order_known(
    images, code, threshold, stripe, wrapped, pair, thr, second, limit: float, full: int
) -> np.ndarray:
    """Complementary codes: every bit passes the contrast test, or all but the weakest
    do and deciding that one the other way leaves the fringe order unchanged (a pixel
    on that bit's stripe edge, :func:`~.fringes.order_ignores_bit`)."""
    ok = _bits_pass(pair, thr, limit, full)
    doubt = np.flatnonzero(~ok & (second >= np.float32(limit)))
    if doubt.size:
        weight = weakest_bit(images, code, threshold, doubt)
        ok.ravel()[doubt] = order_ignores_bit(
            code, stripe.ravel()[doubt], wrapped.ravel()[doubt], weight
        )
    return ok


def _bits_pass(
    pair: np.ndarray | None, thr: np.ndarray | None, limit: float, full: int
) -> np.ndarray | bool:
    """Every bit's contrast at least ``limit`` (pairs ``|I - I_inv|``, thresholded bits
    ``2 |I - t|``). Integer contrasts: c >= t exactly when c >= ceil(t); 2 c >= t when
    c >= ceil(t / 2)."""
    ok: np.ndarray | bool = True
    if pair is not None:
        ok = ok & (pair >= _level(math.ceil(limit), full))
    if thr is not None:
        ok = ok & (thr >= _level(math.ceil(limit / 2.0), full))
    return ok


def _level(value: int, full: int) -> int:
    """A threshold clamped to the images' range of grey levels."""
    return min(max(value, 0), full)


def _smallest(arrays: list[np.ndarray]) -> np.ndarray | None:
    if not arrays:
        return None
    return arrays[0] if len(arrays) == 1 else np.minimum(arrays[0], arrays[1])


def _maximum(images: list[np.ndarray]) -> np.ndarray:
    peak = images[0].copy()
    for image in images[1:]:
        cv2.max(peak, image, dst=peak)
    return peak


def _mean(images: list[np.ndarray]) -> np.ndarray:
    total = np.zeros(images[0].shape, np.float32)
    for image in images:
        total = cv2.add(total, image, dtype=cv2.CV_32F)
    return total / np.float32(len(images))
