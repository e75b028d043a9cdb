"""The design's dependency rule, checked by parsing every import in src/probescan.

geometry depends on nothing of ours; camera, structured_light, flag, probe and
inspection on geometry and on each other downward (in that order); sim on those;
devices on those, hardware and sim; io (the file formats) on the pure layers only; app on
the pure layers, devices, hardware, io and session, never on sim (but for the studies of
the simulator itself: :data:`SIM_STUDIES`); cli on app and io (the files a command reads
and writes); web only on app. The leaf module ``probescan.errors`` may be imported by every
layer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "probescan"

# Each layer and the layers it may import (besides itself and probescan.errors).
PURE_ORDER = ["geometry", "camera", "structured_light", "flag", "probe", "inspection"]
ALLOWED: dict[str, set[str]] = {layer: set(PURE_ORDER[:i]) for i, layer in enumerate(PURE_ORDER)}
ALLOWED["sim"] = set(PURE_ORDER)
ALLOWED["hardware"] = set(PURE_ORDER) | {"sim"}
ALLOWED["session"] = set(PURE_ORDER)
ALLOWED["io"] = set(PURE_ORDER)
ALLOWED["devices"] = set(PURE_ORDER) | {"hardware", "sim"}
ALLOWED["app"] = set(PURE_ORDER) | {"devices", "hardware", "io", "session"}
ALLOWED["cli"] = {"app", "io"}
ALLOWED["web"] = {"app"}
LEAVES = {"errors", "_lazy", "_workers"}  # imported by any layer: they import nothing of ours

SIM_STUDIES = {
    "app/bench_tracking.py",
    "app/campaign_renders.py",
    "app/acceptance.py",
}
"""Modules of app that study the simulator itself and may import sim: the tracking
campaign (its renders and their truth) and the scanner's acceptance test on the virtual
rig's test bodies."""

CLI_SERVES_WEB = {"cli/serve.py"}
"""The command that starts the web server, and so may import web (the page's app)."""


def _probescan_imports(path: Path) -> list[tuple[int, str]]:
    """(line, first sub-package) of every ``probescan.*`` import in a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package_parts = path.relative_to(SRC.parent).with_suffix("").parts[:-1]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                base = package_parts[: len(package_parts) - node.level + 1]
                names = [".".join(base + ((node.module,) if node.module else ()))]
            else:
                names = [node.module or ""]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "probescan" and len(parts) > 1:
                found.append((node.lineno, parts[1]))
    return found


def _layer_files() -> list[tuple[str, Path]]:
    return [
        (path.relative_to(SRC).parts[0], path)
        for path in sorted(SRC.rglob("*.py"))
        if len(path.relative_to(SRC).parts) > 1
    ]


def test_every_layer_is_known():
    layers = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert layers <= set(ALLOWED), f"layers without a rule: {layers - set(ALLOWED)}"


@pytest.mark.parametrize("layer,path", _layer_files(), ids=lambda v: str(v))
def test_imports_follow_the_layer_rule(layer, path):
    allowed = set(ALLOWED[layer])
    if path.relative_to(SRC).as_posix() in SIM_STUDIES:
        allowed.add("sim")
    if path.relative_to(SRC).as_posix() in CLI_SERVES_WEB:
        allowed.add("web")
    bad = [
        f"{path.relative_to(SRC.parent)}:{line} imports probescan.{target}"
        for line, target in _probescan_imports(path)
        if target != layer and target not in LEAVES and target not in allowed
    ]
    assert not bad, "layer rule broken:\n" + "\n".join(bad)


def test_the_checker_catches_a_violation(tmp_path, monkeypatch):
    """A geometry module importing camera must be caught (the check can fail)."""
    fake = SRC / "geometry" / "_probe_violation.py"
    monkeypatch.setattr(
        Path, "read_text", lambda self, encoding=None: "from probescan.camera import model\n"
    )
    assert _probescan_imports(fake) == [(1, "camera")]
    assert "camera" not in ALLOWED["geometry"]


def test_the_studies_exist():
    """Each exception names a module that is there (a renamed study drops its licence)."""
    missing = [m for m in SIM_STUDIES | CLI_SERVES_WEB if not (SRC / m).exists()]
    assert not missing, missing
