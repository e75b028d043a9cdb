"""Fixtures of the probe tests: the paper's rig and the nominal flag."""

from __future__ import annotations

import pytest

from probescan.flag.model import nominal_flag
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="session")
def rig():
    return paper_rig().stereo


@pytest.fixture(scope="session")
def flag():
    return nominal_flag()
