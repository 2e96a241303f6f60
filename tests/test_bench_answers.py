"""bench/ scripts that read only committed reports regenerate their committed tables (a script
that no longer runs, or reads the rows otherwise, fails here)."""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


def test_resolution_answer_regenerates_its_committed_table(tmp_path, capsys):
    import resolution_answer
    out = tmp_path / "resolution_answer.md"
    resolution_answer.main(["-o", str(out)])
    committed = (ROOT / "bench" / "results" / "resolution_answer.md").read_text().splitlines()
    made = out.read_text().splitlines()
    assert made[1:] == committed[1:] and len(made) > 10        # the first line: the command that made it
