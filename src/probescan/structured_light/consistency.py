"""Is a capture the sequence it is decoded as? Two figures: code plausibility, phase residual.

A projected code seen by a camera is piecewise smooth: neighbouring pixels on one surface
see neighbouring projector pixels, and only depth edges and shadows break that. Images
that are not the sequence's, or not in its order (pure noise, a reversed list, the Gray
frames taken for phase frames), still decode many pixels as "valid" (each pixel's test
sees only its own values), but to codes that jump between neighbours. The figure is
the fraction of neighbouring valid pixel pairs (right and lower neighbours) whose every
coded direction differs by at most :data:`NEIGHBOUR_STEP_PX` projector pixels; captures of
the sequence give over 99 % (docs/sequences.md, "Is it the sequence?").

Phase frames must also fit the N-step model ``A + B cos(phi + 2 pi n / N)``: the *phase
residual* is the median, over lit pixels (modulation at least 3 grey levels), of the RMS
residual of that fit divided by ``B``. Captures give a few hundredths to 0.07 (gamma and
noise); Gray frames taken for phase frames (a reversed list, the Gray frames first) or
noise give 1 or more.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.sequence import PatternSequence

NEIGHBOUR_STEP_PX = 4.0
"""Largest step in projector pixels between two neighbouring pixels of one surface (a
camera pixel covers well under 4 projector pixels on any usable capture)."""
REFUSE_BELOW = 0.9
"""Plausibility under which a capture is refused: not this sequence, or out of order."""
WARN_BELOW = 0.97
"""Plausibility under which a capture is decoded with a warning."""
MIN_PAIRS = 1000
"""Fewer valid neighbour pairs than this say nothing either way (no test)."""
RESIDUAL_REFUSE_ABOVE = 0.5
"""Phase residual (RMS residual over ``B``) above which a capture is refused."""
RESIDUAL_WARN_ABOVE = 0.25
"""Phase residual above which a capture is decoded with a warning."""
_RESIDUAL_SAMPLE = 20_000  # lit pixels, evenly spaced, for the residual's median
_LIT_MODULATION = 3.0  # 8-bit grey levels (x257 for 16-bit images)


@dataclass(frozen=True)
class Plausibility:
    """How far the decoded maps look like a projection.

    Attributes
    ----------
    fraction : float
        Neighbouring valid pairs within :data:`NEIGHBOUR_STEP_PX` in every coded
        direction, over all neighbouring valid pairs (NaN without pairs).
    n_pairs : int
        Neighbouring valid pairs counted.
    valid_fraction : float
        Valid pixels over all pixels.
    phase_residual : float
        The phase residual (see the module's note), the larger over the phase
        directions; NaN without phase frames or lit pixels.
    """

    fraction: float
    n_pairs: int
    valid_fraction: float
    phase_residual: float = math.nan

    @property
    def verdict(self) -> str:
        """``"ok"``, ``"warn"``, ``"refuse"``, or ``"unknown"`` (nothing to judge by)."""
        judged = self.n_pairs >= MIN_PAIRS
        residual = self.phase_residual
        if (judged and self.fraction < REFUSE_BELOW) or residual > RESIDUAL_REFUSE_ABOVE:
            return "refuse"
        if (judged and self.fraction < WARN_BELOW) or residual > RESIDUAL_WARN_ABOVE:
            return "warn"
        return "ok" if judged or math.isfinite(residual) else "unknown"

    def describe(self) -> str:
        """The figures in one phrase."""
        text = (
            f"{self.fraction:.1%} of {self.n_pairs} neighbouring decoded pixel pairs differ by "
            f"at most {NEIGHBOUR_STEP_PX:g} projector px (a capture of the sequence gives over "
            f"99 %), {self.valid_fraction:.1%} of the pixels decoded"
        )
        if math.isfinite(self.phase_residual):
            text += (
                f", phase residual {self.phase_residual:.2f} of the modulation (a capture gives "
                "under 0.1)"
            )
        return text


def plausibility(
    maps: DecodedMaps,
    images: Sequence[np.ndarray] | None = None,
    sequence: PatternSequence | None = None,
) -> Plausibility:
    """The figures of one camera's decoded maps (see the module's note); the phase
    residual needs the ``images`` and their ``sequence``."""
    valid = maps.valid
    coded = [c for c in (maps.u, maps.v) if np.isfinite(c[valid]).any()]
    n_ok = n_pairs = 0
    for a, b in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])):
        both = valid[a] & valid[b]
        ok = both.copy()
        for c in coded:
            with np.errstate(invalid="ignore"):
                ok &= np.abs(c[b] - c[a]) <= NEIGHBOUR_STEP_PX
        n_ok += int(np.count_nonzero(ok))
        n_pairs += int(np.count_nonzero(both))
    fraction = n_ok / n_pairs if n_pairs else float("nan")
    residual = math.nan
    if images is not None and sequence is not None:
        residual = phase_residual(images, sequence, maps)
    return Plausibility(fraction, n_pairs, float(np.count_nonzero(valid)) / valid.size, residual)


def phase_residual(
    images: Sequence[np.ndarray], sequence: PatternSequence, maps: DecodedMaps
) -> float:
    """Median RMS residual of the N-step fit over its amplitude ``B``, over an even sample
    of the lit pixels (``maps.modulation`` of at least 3 grey levels); the larger over
    the phase directions; NaN without phase frames or lit pixels."""
    worst = math.nan
    scale = np.iinfo(images[0].dtype).max / 255.0
    lit = np.flatnonzero(maps.modulation.ravel() >= _LIT_MODULATION * scale)
    if lit.size == 0:
        return worst
    pick = lit[np.linspace(0, lit.size - 1, min(lit.size, _RESIDUAL_SAMPLE)).astype(np.int64)]
    for direction in sequence.directions:
        code = sequence.code(direction)
        if not code.phase:
            continue
        n = len(code.phase)
        shift = code.shift_sign * 2.0 * np.pi * np.arange(n) / n
        values = np.stack([images[i].ravel().take(pick).astype(np.float64) for i in code.phase])
        c = (values * np.cos(shift)[:, None]).sum(axis=0) * (2.0 / n)
        s = (values * np.sin(shift)[:, None]).sum(axis=0) * (2.0 / n)
        amplitude = np.hypot(c, s)
        phi = np.arctan2(-s, c)
        fit = values.mean(axis=0) + amplitude * np.cos(phi + shift[:, None])
        rms = np.sqrt(((values - fit) ** 2).mean(axis=0))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = float(np.median(rms / amplitude))
        if math.isnan(worst) or ratio > worst:
            worst = ratio
    return worst
