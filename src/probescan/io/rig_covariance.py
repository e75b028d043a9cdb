"""The rig calibration's parameter covariance as an optional block of a rig file.

``probescan calibrate-cameras`` writes it beside the rig (:func:`probescan.io.rig.save_rig`,
top-level key ``calibration_covariance``)::

    "calibration_covariance": {
      "format": "probescan.rig_covariance", "version": 1,
      "parameters": ["left.fx", "left.fy", "left.cx", "left.cy", "right.fx", ...,
                     "T_right_left.rx", ..., "T_right_left.tz", "left.k1", ..., "right.k3"],
      "cov": [[...], ...],          # P x P: px^2, rad^2, mm^2 and products
      "sigma_px": 0.05,             # the corner noise the fit's residuals show
      "n_residuals": 10560, "n_parameters": 114}

The parameters are those of :func:`probescan.camera.rig_covariance.rig_parameter_names`
(the rotation as a small rotation vector applied on the left of ``T_right_left``'s).
A rig file without the block is a rig whose uncertainty is unknown: the tip's predicted
covariance then leaves the rig's part out.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from probescan.camera.model import StereoRig
from probescan.camera.rig_covariance import RigCovariance, rig_parameter_names
from probescan.errors import InputError

KEY = "calibration_covariance"
FORMAT = "probescan.rig_covariance"
VERSION = 1


def covariance_to_dict(c: RigCovariance) -> dict[str, Any]:
    """The block (JSON-ready) of a rig calibration's covariance."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "parameters": list(c.names),
        "cov": c.cov.tolist(),
        "sigma_px": float(c.sigma_px),
        "n_residuals": int(c.n_residuals),
        "n_parameters": int(c.n_parameters),
    }


def covariance_from_metadata(
    metadata: Mapping[str, Any], rig: StereoRig, *, source: str
) -> RigCovariance | None:
    """The covariance a rig file's metadata holds (None when it holds none).

    Raises
    ------
    InputError
        Naming ``source``: a block of another format or a newer version, parameters that
        are not this rig's, or a matrix that is not a finite symmetric P x P one with a
        non-negative diagonal.
    """
    d = metadata.get(KEY)
    if d is None:
        return None
    where = f"{KEY}:"
    if not isinstance(d, Mapping) or d.get("format") != FORMAT:
        raise InputError(source, f'{where} not a "{FORMAT}" block')
    version = d.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InputError(source, f"{where} 'version' must be a positive integer, got {version!r}")
    if version > VERSION:
        raise InputError(
            source, f"{where} version {version} is newer than this probescan reads (up to "
            f"{VERSION}); upgrade probescan",
        )  # fmt: skip
    names = tuple(rig_parameter_names(rig))
    if tuple(d.get("parameters", ())) != names:
        raise InputError(
            source, f"{where} its parameters are not this rig's ({len(names)}: "
            f"{', '.join(names[:4])}, ..., {names[-1]})",
        )  # fmt: skip
    try:
        cov = np.array(d.get("cov"), dtype=np.float64)
        sigma = float(d.get("sigma_px"))
        n_res, n_par = int(d.get("n_residuals")), int(d.get("n_parameters"))
    except (TypeError, ValueError):
        raise InputError(
            source, f"{where} 'cov', 'sigma_px' or the counts are not numbers"
        ) from None
    p = len(names)
    if (
        cov.shape != (p, p)
        or not np.all(np.isfinite(cov))
        or not np.allclose(cov, cov.T, rtol=1e-9, atol=0.0)
        or np.any(np.diag(cov) < 0)
    ):
        raise InputError(source, f"{where} 'cov' must be a finite symmetric {p}x{p} matrix")
    cov.setflags(write=False)
    return RigCovariance(names, cov, sigma, n_res, n_par)
