"""The public API: every name in each package's ``__all__`` resolves, and importing a
package loads none of the heavy dependencies its names would (they load on first use)."""

from __future__ import annotations

import importlib
import json
import pkgutil
import re
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import pytest

import probescan

PACKAGES = [
    "probescan",
    "probescan.camera",
    "probescan.devices",
    "probescan.flag",
    "probescan.geometry",
    "probescan.geometry.features",
    "probescan.hardware",
    "probescan.inspection",
    "probescan.io",
    "probescan.probe",
    "probescan.session",
    "probescan.structured_light",
]
HEAVY = ("cv2", "scipy", "trimesh", "embreex", "matplotlib", "serial", "sdl2", "harvesters")
# structured_light imports decode and reconstruct with itself (their names are their
# modules' names), and with them OpenCV and SciPy
LOADED_WITH = {"probescan.structured_light": {"cv2", "scipy"}}


@pytest.mark.parametrize("name", PACKAGES)
def test_every_public_name_resolves(name):
    package = importlib.import_module(name)
    assert package.__all__, f"{name} lists no API"
    assert len(set(package.__all__)) == len(package.__all__)
    for attr in package.__all__:
        assert getattr(package, attr) is not None, f"{name}.{attr}"
        assert attr in dir(package)
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        package.not_a_name  # noqa: B018


@pytest.mark.parametrize("name", PACKAGES)
def test_names_stay_what_they_are_once_every_module_is_imported(name):
    """Importing a module sets its package's attribute of that name to the module: a
    function or class of the API must not share its name with a module of its package."""
    package = importlib.import_module(name)
    for info in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{name}.{info.name}")
    for attr in package.__all__:
        value = getattr(package, attr)
        if isinstance(value, types.ModuleType):
            assert value.__name__ == f"{name}.{attr}", f"{name}.{attr} is {value.__name__}"
        else:
            assert not isinstance(value, types.ModuleType)
    if name == "probescan.structured_light":
        assert callable(package.decode) and callable(package.reconstruct)


@pytest.mark.parametrize("name", PACKAGES)
def test_importing_a_package_loads_no_heavy_dependency(name):
    code = (
        f"import json, sys; import {name}; "
        f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    loaded = set(json.loads(done.stdout))
    assert loaded <= LOADED_WITH.get(name, set()), f"import {name} loads {sorted(loaded)}"


def test_top_level_names_the_version_and_the_sub_packages():
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert probescan.__version__ == pyproject["project"]["version"]
    assert {"camera", "structured_light", "probe", "inspection", "geometry"} <= set(
        probescan.__all__
    )
    assert isinstance(probescan.geometry, types.ModuleType)


def test_the_readme_names_what_exists():
    """Each `probescan.X` the README names imports, and the names it gives after it resolve."""
    text = (Path(__file__).parents[1] / "README.md").read_text()
    named = re.findall(r"`(probescan\.[a-z_.]+)`(?: \(([^)]*)\))?", text)
    assert any(module == "probescan.probe" for module, _ in named)
    for module, names in named:
        package = importlib.import_module(module)
        for attr in re.findall(r"`([A-Za-z_]+)`", names):
            assert attr in package.__all__, f"README: {module}.{attr}"


@pytest.mark.parametrize(
    ("module", "opener", "blocked", "message"),
    [
        ("probescan.hardware.projector", "_sdl", "sdl2", "pip install 'probescan[projector]'"),
        (
            "probescan.hardware.camera_genicam",
            "_harvester",
            "harvesters.core",
            "pip install 'probescan[genicam]'",
        ),
    ],
)
def test_a_missing_hardware_package_is_named_on_use(monkeypatch, module, opener, blocked, message):
    """The hardware back-ends import without their packages; opening one names the extra."""
    from probescan.errors import HardwareError

    monkeypatch.setitem(sys.modules, blocked, None)  # import raises ImportError
    with pytest.raises(HardwareError, match=re.escape(message)):
        getattr(importlib.import_module(module), opener)()
