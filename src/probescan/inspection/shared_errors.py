"""Errors shared between probed points: one draw of a source moves every point measured
with it.

A probed point's covariance holds parts that are one error common to many presses: a
face's tip calibration (every press through that face), the rig calibration (every
press). Each point carries its first-order sensitivity ``S`` to each such source (3 x P
per source: :attr:`probescan.probe.measure.TipMeasurement.shared_errors`), and each
source its covariance ``C`` (P x P). :class:`SharedErrors` stacks them: per point the
gain ``G = S L`` (3 x Q) with ``L L^T = C`` for every source side by side, so that one
standard normal draw ``w`` (Q,) per Monte-Carlo trial gives every point's shared error
``G w``; what the covariance holds besides, ``cov - G G^T``, is independent between
points.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from probescan.errors import InputError


def _factor(cov: np.ndarray) -> np.ndarray:
    """(P, P) ``L`` with ``L L^T = cov`` (negative rounding eigenvalues clipped)."""
    w, U = np.linalg.eigh(0.5 * (cov + cov.T))
    return U * np.sqrt(np.clip(w, 0.0, None))


@dataclass(frozen=True, eq=False)
class SharedErrors:
    """The shared error sources of N points.

    Parameters
    ----------
    gain : ndarray of shape (N, 3, Q), float64, mm
        Each point's error per one-sigma error of the Q independent components of all
        sources (the columns of each source's covariance factor, sources in ``sources``
        order); zero where a point does not depend on a source.
    sources : tuple of str
        The sources' names.
    """

    gain: np.ndarray
    sources: tuple[str, ...]

    @classmethod
    def from_sensitivities(
        cls,
        sensitivities: Sequence[Mapping[str, np.ndarray]],
        covariances: Mapping[str, np.ndarray],
    ) -> SharedErrors:
        """The sources of points from each point's sensitivities and each source's
        covariance.

        Parameters
        ----------
        sensitivities : sequence of mapping of str to ndarray of shape (3, P)
            Per point, its sensitivity to each source it depends on (mm per unit of the
            source's parameters).
        covariances : mapping of str to ndarray of shape (P, P)
            Every named source's covariance.

        Raises
        ------
        InputError
            A source without a covariance, or one whose sizes disagree.
        """
        names = tuple(sorted({n for s in sensitivities for n in s}))
        factors = []
        for name in names:
            if name not in covariances:
                raise InputError("shared errors", f"no covariance of the source {name!r}")
            C = np.asarray(covariances[name], dtype=np.float64)
            if C.ndim != 2 or C.shape[0] != C.shape[1]:
                raise InputError("shared errors", f"{name}: a covariance is P x P, got {C.shape}")
            factors.append(_factor(C))
        widths = [L.shape[0] for L in factors]
        starts = np.concatenate([[0], np.cumsum(widths)]).astype(int)
        gain = np.zeros((len(sensitivities), 3, int(starts[-1])))
        for n, sens in enumerate(sensitivities):
            for j, name in enumerate(names):
                if name not in sens:
                    continue
                S = np.asarray(sens[name], dtype=np.float64)
                if S.shape != (3, widths[j]):
                    raise InputError("shared errors", f"{name}: a sensitivity of shape {S.shape}"
                                     f" for a covariance of {widths[j]} x {widths[j]}")  # fmt: skip
                gain[n, :, starts[j] : starts[j + 1]] = S @ factors[j]
        gain.setflags(write=False)
        return cls(gain, names)

    @property
    def n_components(self) -> int:
        """Q, the independent one-sigma components drawn per trial."""
        return int(self.gain.shape[2])

    def cov(self) -> np.ndarray:
        """Each point's covariance (N, 3, 3) from the shared sources, mm^2."""
        return np.einsum("nik,njk->nij", self.gain, self.gain)

    def independent(self, cov: np.ndarray) -> np.ndarray:
        """What each point's covariance (N, 3, 3) holds besides the shared part: ``cov -
        G G^T``, its negative rounding eigenvalues clipped to zero."""
        d = np.asarray(cov, dtype=np.float64) - self.cov()
        w, U = np.linalg.eigh(0.5 * (d + np.swapaxes(d, 1, 2)))
        return np.einsum("nik,nk,njk->nij", U, np.clip(w, 0.0, None), U)
