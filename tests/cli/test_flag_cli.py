"""``probescan flag artwork | model | detect``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pypdfium2

from probescan.cli.main import main


def test_model_and_artwork_commands(tmp_path, capsys):
    model = tmp_path / "flag.json"
    assert main(["flag", "model", "-o", str(model), "--name", "test flag", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["faces"] == 7 and summary["corners_per_face"] == 30
    assert json.loads(model.read_text())["name"] == "test flag"
    pdf = tmp_path / "flag.pdf"
    assert main(["flag", "artwork", "-o", str(pdf), "--flag", str(model)]) == 0
    assert "wrote" in capsys.readouterr().out
    doc = pypdfium2.PdfDocument(str(pdf))
    assert len(doc) == 1
    doc.close()


def test_detect_command_json_and_errors(tmp_path, capsys):
    pdf = tmp_path / "flag.pdf"
    assert main(["flag", "artwork", "-o", str(pdf)]) == 0
    doc = pypdfium2.PdfDocument(str(pdf))
    image = doc[0].render(scale=150 / 72, grayscale=True).to_numpy()
    doc.close()
    image = image[:, :, 0] if image.ndim == 3 else image
    png = tmp_path / "page.png"
    cv2.imwrite(str(png), np.ascontiguousarray(image))
    capsys.readouterr()
    overlay = tmp_path / "overlay.png"
    assert main(["flag", "detect", str(png), "--overlay", str(overlay), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [f["id"] for f in result["faces"]] == list(range(1, 8))
    assert all(f["accepted"] for f in result["faces"])
    assert overlay.is_file()
    assert main(["flag", "detect", str(tmp_path / "missing.png")]) == 1
    err = capsys.readouterr().err
    assert "missing.png" in err and "no such file" in err
    (tmp_path / "bad.json").write_text("{")
    assert main(["flag", "detect", str(png), "--flag", str(tmp_path / "bad.json")]) == 1
    assert "bad.json" in capsys.readouterr().err
