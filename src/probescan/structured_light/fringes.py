"""The per-direction kernels of decoding: N-step phase, Gray stripes, fringe-order unwrapping.

Whole-image operations on one camera's captures (a list of 2-D uint8 or uint16 arrays,
indexed by the frame indices of a :class:`DirectionCode`), with OpenCV's vectorised
kernels: bit decisions and contrasts in the images' integer type, phase in float32.
``decode.decode`` combines them with the validity tests; the formulas are in
docs/sequences.md.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from probescan.structured_light.sequence import DirectionCode, PatternSequence

_TWO_PI = 2.0 * math.pi


def wrapped_phase(
    images: list[np.ndarray], code: DirectionCode
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N-step least-squares phase of one direction.

    Parameters
    ----------
    images : list of ndarray (H, W), uint8 or uint16
        All the captures; ``code.phase[n]`` indexes step ``n``.
    code : DirectionCode
        A direction with phase frames.

    Returns
    -------
    wrapped : ndarray (H, W), float32, rad
        ``phi`` in [-pi, pi] of ``I_n = A + B cos(phi + shift_sign 2 pi n / N)``.
    amplitude : ndarray (H, W), float32, grey levels
        ``B``, the modulation.
    total : ndarray (H, W), float32, grey levels
        The sum of the N frames (``N A``).
    """
    steps = len(code.phase)
    shape = images[code.phase[0]].shape
    num = np.zeros(shape, np.float32)  # sum I_n * (-s sin d_n): B N/2 sin(phi)
    den = np.zeros(shape, np.float32)  # sum I_n * cos d_n:       B N/2 cos(phi)
    total = np.zeros(shape, np.float32)
    for n, index in enumerate(code.phase):
        delta = _TWO_PI * n / steps
        image = images[index]
        sin_w = -code.shift_sign * math.sin(delta)
        cos_w = math.cos(delta)
        if abs(sin_w) > 1e-12:
            num = cv2.addWeighted(image, sin_w, num, 1.0, 0.0, dtype=cv2.CV_32F)
        if abs(cos_w) > 1e-12:
            den = cv2.addWeighted(image, cos_w, den, 1.0, 0.0, dtype=cv2.CV_32F)
        total = cv2.add(total, image, dtype=cv2.CV_32F)
    wrapped = np.arctan2(num, den)
    amplitude = cv2.magnitude(num, den)
    amplitude *= np.float32(2.0 / steps)
    return wrapped, amplitude, total


def phase_mean_threshold(
    images: list[np.ndarray], sequence: PatternSequence, code: DirectionCode, dtype: np.dtype
) -> np.ndarray:
    """floor(mean) of the phase frames (this direction's, else all).

    For integer intensities ``I > floor(m)`` exactly when ``I > m``: the integer
    threshold decides the bits as the float mean would.
    """
    indices = list(code.phase)
    if not indices:
        indices = [i for d in sequence.directions for i in sequence.code(d).phase]
    total = np.zeros(images[0].shape, np.int32)
    for i in indices:
        total = cv2.add(total, images[i], dtype=cv2.CV_32S)
    return (total // len(indices)).astype(dtype)


def gray_stripes(
    images: list[np.ndarray], code: DirectionCode, threshold: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """Stripe index of one direction's Gray code and its bit contrasts.

    Returns the stripe index (uint8 or uint16), the smallest ``|I - I_inverse|`` over
    the bits with an inverse frame, the smallest ``|I - threshold|`` over the others
    (image dtype, ``None`` where no bit is of that kind), the second smallest bit
    contrast in the units of :attr:`DecodedMaps.bit_contrast` (pairs as they are,
    thresholded bits doubled; float32; ``None`` for a single bit). With a complementary
    code one ambiguous bit may leave the fringe order known (see :func:`weakest_bit`,
    :func:`order_ignores_bit`).

    Bits are decided as 0/255 masks; the Gray-to-binary conversion is a running XOR of
    the masks, and the binary bits are packed into a low and a high byte with byte-wide
    operations, several times faster than 16-bit arithmetic per bit.
    """
    shape = images[code.gray[0]].shape
    low = np.zeros(shape, np.uint8)
    high = np.zeros(shape, np.uint8) if code.bits > 8 else None
    binary = np.zeros(shape, np.uint8)
    scratch = np.empty(shape, np.uint8)
    pair_min = thr_min = None
    # the two smallest contrasts over all bits, in the images' type while the bits are
    # of one kind (pairs, or thresholded bits whose contrast is doubled at the end), in
    # float32 bit-contrast units if mixed
    mixed = len({inverse is None for inverse in code.gray_inverse}) > 1
    first = second = None
    for k, (index, inverse) in enumerate(zip(code.gray, code.gray_inverse, strict=True)):
        image = images[index]
        reference = images[inverse] if inverse is not None else threshold
        bit = cv2.compare(image, reference, cv2.CMP_GT)
        cv2.bitwise_xor(binary, bit, dst=binary)
        weight = 1 << (code.bits - 1 - k)
        target = low
        if weight >= 256:
            target, weight = high, weight >> 8
        np.bitwise_and(binary, weight, out=scratch)
        np.bitwise_or(target, scratch, out=target)
        diff = cv2.absdiff(image, reference)
        contrast = diff
        if mixed:
            contrast = diff.astype(np.float32) * np.float32(1.0 if inverse is not None else 2.0)
        if first is None:
            first = contrast.copy()
        else:
            upper = cv2.max(first, contrast)
            second = upper if second is None else cv2.min(second, upper, dst=second)
            cv2.min(first, contrast, dst=first)
        if inverse is not None:
            pair_min = diff if pair_min is None else cv2.min(pair_min, diff, dst=pair_min)
        else:
            thr_min = diff if thr_min is None else cv2.min(thr_min, diff, dst=thr_min)
    if second is not None and not mixed:
        doubled = code.gray_inverse[0] is None
        second = second.astype(np.float32) * np.float32(2.0 if doubled else 1.0)
    if high is None:
        return low, pair_min, thr_min, second
    stripe = cv2.merge([low, high]).view(np.uint16).reshape(shape)  # little-endian bytes
    return stripe, pair_min, thr_min, second


def weakest_bit(
    images: list[np.ndarray], code: DirectionCode, threshold: np.ndarray | None, index: np.ndarray
) -> np.ndarray:
    """Binary weight (int32) of the Gray bit with the smallest contrast (pairs as they
    are, thresholded bits doubled) at the flat pixel indices ``index``: for the few
    pixels whose bits are in doubt, not worth a pass over every image."""
    best = np.full(index.size, np.inf)
    weight = np.zeros(index.size, np.int32)
    for k, (frame, inverse) in enumerate(zip(code.gray, code.gray_inverse, strict=True)):
        reference = images[inverse] if inverse is not None else threshold
        value = images[frame].ravel().take(index).astype(np.float64)
        contrast = np.abs(value - reference.ravel().take(index))
        if inverse is None:
            contrast *= 2.0
        lower = contrast < best
        best[lower] = contrast[lower]
        weight[lower] = 1 << (code.bits - 1 - k)
    return weight


def fringe_order(code: DirectionCode, stripe: np.ndarray | None, wrapped: np.ndarray) -> np.ndarray:
    """Fringe order ``K`` (int32, same shape) from the stripe index and the wrapped phase
    (the complementary rule for half-period stripes; 0 without a Gray code)."""
    if stripe is None:
        return np.zeros(wrapped.shape, np.int32)
    if not code.complementary:
        return stripe
    # Zhang et al. 2012: the half-period code is right near the period's edges,
    # where the period code (its leading bits) may be off by one.
    # With the odd half-period: fine = coarse + 1 = (stripe + 1) >> 1.
    stripe = stripe.astype(np.int32)
    odd = stripe & 1
    order = stripe >> 1
    order += odd * (wrapped <= np.float32(-math.pi / 2))
    order -= (1 - odd) * (wrapped >= np.float32(math.pi / 2))
    return order


def order_ignores_bit(
    code: DirectionCode, stripe: np.ndarray, wrapped: np.ndarray, weight: np.ndarray
) -> np.ndarray:
    """Whether the fringe order stays the same with the Gray bit of binary ``weight``
    decided the other way (1-D arrays of the pixels in question; bool).

    Flipping the Gray bit of weight ``2^j`` flips binary bits ``j .. 0`` of the stripe
    index. A pixel on that bit's stripe edge then decodes to the neighbouring stripe,
    and the complementary rule gives the same order for both: at a period edge (a
    leading bit's edge) the phase is near +-pi and the half-period bit decides; in the
    middle of a period (the half-period bit's edge) the phase is near 0 and the leading
    bits do. Anywhere else the flipped bit moves the order, and the pixel's order is
    not known.
    """
    stripe = stripe.astype(np.int32)
    other = stripe ^ ((weight.astype(np.int32) << 1) - 1)
    return fringe_order(code, stripe, wrapped) == fringe_order(code, other, wrapped)


def unwrap(
    code: DirectionCode, stripe: np.ndarray | None, wrapped: np.ndarray | None
) -> np.ndarray:
    """Projector coordinate from the stripe index and the wrapped phase.

    Parameters
    ----------
    code : DirectionCode
    stripe : ndarray (H, W), unsigned int, or None
        Gray stripe index (from :func:`gray_stripes`); ``None`` for a direction without a
        Gray code (one period across the projector).
    wrapped : ndarray (H, W), float32, rad, or None
        Phase from :func:`wrapped_phase`; ``None`` for a pure Gray code.

    Returns
    -------
    ndarray (H, W), float32, projector pixels
        ``origin + (phi + pi) P / (2 pi) + K P`` with the fringe order ``K`` of the stripe
        (the complementary rule for half-period stripes); the stripe's centre for a pure
        Gray code. Not masked: the caller tests validity.
    """
    if wrapped is None:
        offset = (code.stripe_px - 1.0) / 2.0  # centre of the stripe's pixels
        coord = stripe.astype(np.float32)
        if code.stripe_px != 1.0 or offset != 0.0:
            coord = coord * np.float32(code.stripe_px) + np.float32(offset)
        return coord
    order = fringe_order(code, stripe, wrapped)
    period = np.float32(code.period_px)
    coord = (wrapped + np.float32(math.pi)) * (period / np.float32(_TWO_PI))
    coord += order.astype(np.float32) * period
    if code.origin_px != 0.0:
        coord += np.float32(code.origin_px)
    return coord
