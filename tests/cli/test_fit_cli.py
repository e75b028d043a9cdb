"""``probescan fit``: the JSON keys, ball-tip compensation, warnings and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from probescan.cli.main import main


def run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def _csv(path, p, header="x,y,z", cov=None):
    lines = [header + (",cov_mm2" if cov is not None else "")]
    for i, row in enumerate(p):
        cells = [f"{v:.9f}" for v in row]
        if cov is not None:
            cells.append(";".join(f"{v:.9g}" for v in np.ravel(cov[i])))
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _bore(n=20, r=8.5, arc_deg=360.0):
    t = np.radians(np.linspace(0, arc_deg, n, endpoint=False))
    z = np.tile([0.0, 5.0, 10.0, 15.0], n // 4 + 1)[:n]
    return np.column_stack([r * np.cos(t) + 40, r * np.sin(t) - 10, z + 200])


def test_cylinder_json_with_a_ball(tmp_path, capsys):
    path = _csv(tmp_path / "bore.csv", _bore())
    status, out, err = run(capsys, "fit", "cylinder", path, "--tip-radius", 1.5,
                           "--material", "outside", "--json")  # fmt: skip
    assert status == 0, err
    d = json.loads(out)
    assert {"kind", "method", "n_points", "point", "axis", "radius_mm", "rms_mm", "form_mm",
            "std"} <= set(d)  # fmt: skip
    assert d["kind"] == "cylinder" and d["method"] == "lsq" and d["n_points"] == 20
    assert d["radius_mm"] == pytest.approx(10.0, abs=1e-9)
    assert abs(d["axis"][2]) == pytest.approx(1.0, abs=1e-12)
    assert err == ""


def test_session_export_columns_give_the_uncertainty(tmp_path, capsys):
    p = _bore()
    cov = np.broadcast_to(np.diag([1e-4, 1e-4, 4e-4]), (len(p), 3, 3))
    path = _csv(tmp_path / "export.csv", p, header="x_mm,y_mm,z_mm", cov=cov)
    status, out, err = run(capsys, "fit", "circle", path, "--json", "--method", "min-circumscribed")
    assert status == 0, err
    d = json.loads(out)
    assert d["cov_source"] == "point covariances"
    assert d["std"]["radius_mm"] > 0


def test_partial_arc_warns_on_stderr_and_in_json(tmp_path, capsys):
    arc = _bore(n=12, arc_deg=30.0)
    arc[:, 2] = 200.0
    path = _csv(tmp_path / "arc.csv", arc)
    status, out, err = run(capsys, "fit", "circle", path, "--json")
    assert status == 0
    assert "probescan: warning: partial circle: the points span 28 deg" in err
    assert any("partial circle" in w for w in json.loads(out)["warnings"])


@pytest.mark.parametrize(
    "rows, args, fragment",
    [
        ("x,y,z\n0,0,0\n1,1,1\n2,2,2\n3,3,3\n", ("plane",), "collinear"),
        ("x,y,z\n0,0,0\n1,0,0\n0,1,0\n", ("plane",), "at least 4 points"),
        ("a,b,c\n0,0,0\n", ("plane",), "names no x,y,z"),
        ("x,y,z\n0,0,zero\n", ("plane",), "line 2: 'zero' is not a number"),
        ("x,y,z\n0,0,0\n1,0,0\n0,1,0\n1,1,0\n", ("plane", "--method", "max-inscribed"),
         "not 'max-inscribed'"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line(tmp_path, capsys, rows, args, fragment):
    path = tmp_path / "points.csv"
    path.write_text(rows, encoding="utf-8")
    status, out, err = run(capsys, "fit", args[0], path, *args[1:])
    assert status == 1
    assert out == ""
    assert len(err.splitlines()) == 1 and err.startswith("probescan: error: ")
    assert fragment in err


def test_missing_file_and_ball_without_material(tmp_path, capsys):
    status, _, err = run(capsys, "fit", "sphere", tmp_path / "none.csv")
    assert status == 1 and "none.csv: no such file" in err
    path = _csv(tmp_path / "bore.csv", _bore())
    status, _, err = run(capsys, "fit", "cylinder", path, "--tip-radius", 1.5)
    assert status == 2 and "--material" in err


def test_fit_of_a_session_export(tmp_path, capsys):
    from probescan.session.journal import RawFrame, Session

    p = _bore()
    frames = [RawFrame(cam, np.zeros((8, 8), np.uint8)) for cam in ("left", "right")]
    with Session.create(tmp_path / "s") as s:
        for q in p:
            a = s.add_acquisition("probe", frames)
            s.add_point(a.id, q, cov_mm2=np.eye(3) * 1e-4, meta={"status": "ok"})
        s.add_acquisition("probe", frames)  # an acquisition without a point
        a = s.add_acquisition("probe", frames)
        s.add_point(a.id, [0.0, 0.0, 0.0], meta={"status": "rejected"})
    status, _, err = run(capsys, "session", "export", tmp_path / "s", "--csv", tmp_path / "e.csv")
    assert status == 0, err
    status, out, err = run(capsys, "fit", "cylinder", tmp_path / "e.csv", "--tip-radius", 1.5,
                           "--material", "outside", "--json")  # fmt: skip
    assert status == 0, err
    d = json.loads(out)
    assert d["n_points"] == 20 and d["cov_source"] == "point covariances"
    assert d["radius_mm"] == pytest.approx(10.0, abs=1e-5)  # the export's 6 decimals
