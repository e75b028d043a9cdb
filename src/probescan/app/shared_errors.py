"""The errors a session's probed points share, in its journal and back.

Each journalled tip's meta holds ``shared_errors``: per shared source, the tip's
sensitivity to it (:attr:`probescan.probe.measure.TipMeasurement.shared_errors`), named
after the calibration file of the session it comes from (its calibration id in the
journal) so that presses measured with different files are never correlated:

- ``tip#<id>:face<k>``: the tip calibration ``<id>`` (``probe.json``), face k; 3 x 3, mm
  per mm of that face's calibrated tip in the flag frame; its covariance is the face's
  ``cov_flag`` in that file;
- ``rig#<id>``: the rig calibration ``<id>`` (``rig.json``); 3 x P per unit of its
  parameters; its covariance is the file's ``calibration_covariance``.

A measured flag model's part has no file that holds its covariance: it stays in the
independent remainder (the point's covariance less its shared parts). A session
journalled without ``shared_errors`` is read with every point's covariance independent,
and one warning says so.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from probescan.errors import InputError
from probescan.inspection.shared_errors import SharedErrors
from probescan.io.probe import read_probe_calibration
from probescan.io.rig import read_rig
from probescan.io.rig_covariance import covariance_from_metadata
from probescan.probe.measure import SHARED_RIG, TipMeasurement
from probescan.session.journal import read_points, read_summary

KEY = "shared_errors"
NOT_JOURNALLED = (
    "{n} of the {total} probed points were journalled without their shared errors (a "
    "session of an older probescan): the tip and rig calibrations' errors are treated "
    "as independent between points, which under-counts the uncertainty of features "
    "probed through one face"
)
_NAME = re.compile(r"^(tip|rig)#(\d+)(?::face(\d+))?$")


def journal_entry(m: TipMeasurement, cal_ids: Mapping[str, int]) -> dict[str, list]:
    """The ``shared_errors`` meta of a tip: its sensitivities to the tip calibration's faces
    and to the rig, named after their calibration ids in the session (``cal_ids``: kind to
    id, ``tip`` and ``rig``); a source whose file is not in the session is left out (its
    part stays independent)."""
    out = {}
    for name, e in m.shared_errors.items():
        kind = "rig" if name == SHARED_RIG else "tip" if name.startswith("tip:") else None
        if kind is None or cal_ids.get(kind) is None:
            continue
        out[f"{kind}#{cal_ids[kind]}{name[len(kind) :]}"] = np.asarray(e.sensitivity).tolist()
    return out


def _source_covariance(name: str, session: Path, files: Mapping[int, Any], cache: dict):
    m = _NAME.match(name)
    if m is None:
        raise InputError(str(session), f"a shared error source {name!r} this probescan does "
                         "not know")  # fmt: skip
    kind, cal_id, face = m.group(1), int(m.group(2)), m.group(3)
    record = files.get(cal_id)
    if record is None or record.kind != kind:
        raise InputError(str(session), f"shared error {name}: the session holds no {kind} "
                         f"calibration {cal_id}")  # fmt: skip
    path = session / record.path
    if kind == "tip":
        if cal_id not in cache:
            cache[cal_id] = read_probe_calibration(path)
        return cache[cal_id].face(int(face)).cov_flag
    rig_file = read_rig(path)
    cov = covariance_from_metadata(rig_file.metadata, rig_file.rig, source=str(path))
    if cov is None:
        raise InputError(str(path), f"shared error {name}: the rig file holds no "
                         "calibration_covariance")  # fmt: skip
    return cov.cov


def read_shared_errors(
    session: str | os.PathLike, ids: Sequence[int]
) -> tuple[SharedErrors | None, str | None]:
    """The shared errors of the session's points ``ids`` (in that order), with the
    sources' covariances from the calibration files the session holds.

    Returns
    -------
    shared : SharedErrors or None
        None when any of the points was journalled without them.
    warning : str or None
        Why they are None (:data:`NOT_JOURNALLED`).

    Raises
    ------
    InputError
        A source naming a calibration the session lacks, or a file that does not hold its
        covariance.
    """
    path = Path(session)
    records = {r.id: r for r in read_points(path)}
    metas = [records[i].meta for i in ids]
    lacking = sum(KEY not in meta for meta in metas)
    if lacking:
        return None, NOT_JOURNALLED.format(n=lacking, total=len(metas))
    sens = [{k: np.asarray(v, dtype=np.float64) for k, v in meta[KEY].items()} for meta in metas]
    files = {c.id: c for c in read_summary(path).calibrations}
    cache: dict = {}
    names = sorted({n for s in sens for n in s})
    covs = {n: _source_covariance(n, path, files, cache) for n in names}
    return SharedErrors.from_sensitivities(sens, covs), None
