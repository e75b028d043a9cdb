"""The virtual case study fixture's inspection plan, from the world and a probed session.

``probescan world inspection-plan WORLD --session DIR -o plan.yaml``: each accepted point
of the session is matched with the plan press it was probed at (its acquisition's
``plan_point`` when the probing loop recorded one, else its trigger's press number), and
the points of each of the fixture's features (datums A and B, the bore, the slot's faces)
become that feature's ids in the inspection plan
(:func:`~probescan.devices.features.inspection_plan`), written as YAML for
``probescan inspect --plan``.
"""

from __future__ import annotations

import os
from typing import Any

import yaml

from probescan.devices.features import characteristic_truths, inspection_plan
from probescan.devices.world import read_world
from probescan.errors import InputError
from probescan.io.files import check_output_file, write_text_atomic
from probescan.session.journal import read_acquisitions, read_points


def session_presses(session: str | os.PathLike) -> list[tuple[int, int]]:
    """(point id, plan press index from 0) of each accepted point of a session.

    Raises
    ------
    InputError
        No session there, or a point whose acquisition names no press.
    """
    acquisitions = {a.id: a for a in read_acquisitions(session)}
    out = []
    for p in read_points(session):
        if p.meta.get("status", "ok") != "ok":
            continue
        a = acquisitions.get(p.acquisition_id)
        k = None if a is None else a.meta.get("plan_point")
        if k is None and a is not None and a.trigger_seq is not None:
            k = a.trigger_seq - 1
        if k is None:
            raise InputError(str(session), f"point {p.id}: its acquisition names no press of "
                             "the plan")  # fmt: skip
        out.append((p.id, int(k)))
    return out


def write_inspection_plan(
    world: str | os.PathLike, session: str | os.PathLike, out: str | os.PathLike
) -> dict[str, Any]:
    """Write the fixture's inspection plan for ``session``'s points (module doc).

    Returns
    -------
    dict
        ``plan`` (the path), ``features`` (points per feature), ``truth`` (each
        characteristic's true value).

    Raises
    ------
    InputError
        A bad world or session, a feature without an accepted point, an unwritable output.
    """
    check_output_file(out)
    w = read_world(world)
    plan = inspection_plan(w, session_presses(session), str(world))
    text = ("# The case study fixture's inspection plan (probescan world inspection-plan)\n"
            + yaml.safe_dump(plan, sort_keys=False, default_flow_style=None))  # fmt: skip
    write_text_atomic(out, text)
    counts = {f["name"]: len(f.get("points", [])) + len(f.get("points_b", []))
              + len(f.get("points_a", [])) for f in plan["features"]}  # fmt: skip
    return {"plan": str(out), "features": counts,
            "truth": characteristic_truths(w, str(world))}  # fmt: skip
