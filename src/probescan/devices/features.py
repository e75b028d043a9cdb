"""The case study fixture's inspection on the virtual rig: its plan and its truth.

A world made with ``--features`` labels each press of its plan with the fixture's feature
the tip touches (:data:`~probescan.sim.case_study.FEATURE_LABELS`); :func:`inspection_plan`
turns the accepted points of a session probed on that world into the fixture's inspection
plan (:func:`~probescan.sim.case_study.fixture_inspection_plan`), and
:func:`characteristic_truths` gives its characteristics' true values (frame-free: sizes,
form, orientation, and the position in the part's own 3-2-1 frame).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from probescan.devices.world import World
from probescan.errors import InputError
from probescan.sim.case_study import FEATURE_LABELS, FIXTURE_TRUTH, fixture_inspection_plan


def _check(world: World, source: str) -> None:
    if world.part != "case-study" or not any(p.feature for p in world.plan):
        raise InputError(source, "the world's plan probes no feature of the case study's "
                         "fixture (make it with world new --features quick|full)")  # fmt: skip


def inspection_plan(world: World, points: Iterable[tuple[int, int]], source: str) -> dict[str, Any]:
    """The fixture's inspection plan (a YAML plan's dict) for a session's points.

    Parameters
    ----------
    world : World
    points : iterable of (int, int)
        Each accepted point's id in the session and the index (from 0) of the plan press
        it was probed at. A feature whose plan presses a point several times (the same
        contact point) lists each point's presses, averaged (``average_repeats``).
    source : str
        The world file, for messages.

    Raises
    ------
    InputError
        A world without feature presses, a press index outside its plan, or a feature
        with no accepted point (the message names it).
    """
    _check(world, source)
    by_point: dict[str, dict[tuple, list[int]]] = {label: {} for label in FEATURE_LABELS}
    for point_id, k in points:
        if not 0 <= k < len(world.plan):
            raise InputError(source, f"point {point_id} was probed at press {k + 1}, beyond "
                             f"the plan's {len(world.plan)} presses (another world?)")  # fmt: skip
        press = world.plan[k]
        if press.feature is not None:
            key = tuple(np.round(press.p_contact, 6)) if press.p_contact is not None else (k,)
            by_point[press.feature].setdefault(key, []).append(int(point_id))
    empty = [label for label, v in by_point.items() if not v]
    if empty:
        raise InputError(source, f"no accepted point on feature {', '.join(empty)} in the "
                         "session (probed with this world's plan?)")  # fmt: skip
    repeated = {label for label in FEATURE_LABELS if _repeats(world, label)}
    ids = {label: list(v.values()) if label in repeated else [i for g in v.values() for i in g]
           for label, v in by_point.items()}  # fmt: skip
    return fixture_inspection_plan(ids)


def _repeats(world: World, label: str) -> bool:
    """Whether the plan presses a point of feature ``label`` more than once."""
    points = [tuple(np.round(p.p_contact, 6)) for p in world.plan
              if p.feature == label and p.p_contact is not None]  # fmt: skip
    return len(set(points)) < len(points)


def characteristic_truths(world: World, source: str) -> dict[str, float]:
    """The true value of each characteristic of the fixture's plan, by name (mm).

    Raises
    ------
    InputError
        A world without feature presses.
    """
    _check(world, source)
    return dict(FIXTURE_TRUTH)
