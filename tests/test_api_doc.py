"""docs/api.md's Python blocks run, in order and in one namespace, in a temporary folder."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).parents[1] / "docs" / "api.md"


def test_the_blocks_of_api_md_run(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"^```python\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)
    assert len(blocks) >= 3
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "api_md"}
    for number, block in enumerate(blocks, 1):
        exec(compile(block, f"{DOC.name} block {number}", "exec"), namespace)
    assert (tmp_path / "rig.json").is_file() and (tmp_path / "cloud.ply").is_file()
    assert "points" in capsys.readouterr().out
