"""bench/ scripts checked without their long runs: those that read only committed reports
regenerate their committed tables (a script that no longer runs, or reads the rows otherwise,
fails here), and every mutant of bench/mutants.py still finds the code it changes."""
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


def test_every_mutant_finds_the_code_it_changes():
    """A setting or constant that moved leaves its mutant without its text: `make mutants` would
    stop at once, and the table of what CI catches would no longer be re-measurable."""
    import mutants
    mutants.check_applies(mutants.MUTANTS)
    assert len(mutants.MUTANTS) >= 31
