"""Is a capture the sequence it is decoded as? A plausibility figure of the decoded maps.

A projected code seen by a camera is piecewise smooth: neighbouring pixels on one surface
see neighbouring projector pixels, and only depth edges and shadows break that. Images
that are not the sequence's, or not in its order (pure noise, a reversed list, the Gray
frames taken for phase frames), still decode many pixels as "valid" (each pixel's test
sees only its own values), but to codes that jump between neighbours. The figure is
the fraction of neighbouring valid pixel pairs (right and lower neighbours) whose every
coded direction differs by at most :data:`NEIGHBOUR_STEP_PX` projector pixels; captures of
the sequence give over 99 % (docs/sequences.md, "Is it the sequence?").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.structured_light.decode import DecodedMaps

NEIGHBOUR_STEP_PX = 4.0
"""Largest step in projector pixels between two neighbouring pixels of one surface (a
camera pixel covers well under 4 projector pixels on any usable capture)."""
REFUSE_BELOW = 0.9
"""Plausibility under which a capture is refused: not this sequence, or out of order."""
WARN_BELOW = 0.97
"""Plausibility under which a capture is decoded with a warning."""
MIN_PAIRS = 1000
"""Fewer valid neighbour pairs than this say nothing either way (no test)."""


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
    """

    fraction: float
    n_pairs: int
    valid_fraction: float

    @property
    def verdict(self) -> str:
        """``"ok"``, ``"warn"``, ``"refuse"``, or ``"unknown"`` (too few pairs)."""
        if self.n_pairs < MIN_PAIRS:
            return "unknown"
        if self.fraction < REFUSE_BELOW:
            return "refuse"
        return "warn" if self.fraction < WARN_BELOW else "ok"

    def describe(self) -> str:
        """The figures in one phrase."""
        return (
            f"{self.fraction:.1%} of {self.n_pairs} neighbouring decoded pixel pairs differ by "
            f"at most {NEIGHBOUR_STEP_PX:g} projector px ({self.valid_fraction:.1%} of the "
            f"pixels decoded; a capture of the sequence gives over 99 %)"
        )


def plausibility(maps: DecodedMaps) -> Plausibility:
    """The plausibility figure of one camera's decoded maps (see the module's note)."""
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
    return Plausibility(fraction, n_pairs, float(np.count_nonzero(valid)) / valid.size)
