"""``probescan inspect``: a plan's table and files, and one-line errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from probescan.cli.main import main

for _folder in ("app", "inspection"):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / _folder))
from plan_scene import plan_dict  # noqa: E402
from test_inspect_app import make_session  # noqa: E402


def run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_plan_table_and_json(tmp_path, capsys):
    groups = make_session(tmp_path / "s")
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump(plan_dict(groups)), encoding="utf-8")
    status, out, err = run(capsys, "inspect", "--session", tmp_path / "s", "--plan", plan,
                           "--draws", 10, "-o", tmp_path / "r")  # fmt: skip
    assert status == 0, err
    assert "bore diameter" in out and "pass" in out
    status, out, err = run(capsys, "inspect", "--session", tmp_path / "s", "--plan", plan,
                           "--draws", 0, "-o", tmp_path / "r", "--json")  # fmt: skip
    assert status == 0, err
    assert json.loads(out)["format"] == "probescan.inspection_report"


def test_errors_are_one_line(tmp_path, capsys):
    groups = make_session(tmp_path / "s")
    d = plan_dict(groups)
    d["alignment"]["secondary"] = "nothing"
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump(d), encoding="utf-8")
    for argv, fragment in (
        (("--plan", plan), "names a missing feature 'nothing'"),
        (("--scan", tmp_path / "none.ply"), "none.ply"),
        ((), "nothing to inspect against"),
    ):
        status, out, err = run(capsys, "inspect", "--session", tmp_path / "s", *argv,
                               "-o", tmp_path / "r")  # fmt: skip
        assert status == 1 and out == ""
        assert len(err.splitlines()) == 1 and err.startswith("probescan: error: ")
        assert fragment in err
