"""The Examples sections of the API's docstrings run, on small synthetic inputs."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "probescan",
    "probescan.camera.grey",
    "probescan.geometry.features.fit",
    "probescan.geometry.fitting",
    "probescan.geometry.transform",
    "probescan.inspection.features",
    "probescan.io.rig",
    "probescan.probe.measure",
    "probescan.structured_light.decode",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(
        module, optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS, verbose=False
    )
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed"
