"""The generated parts of README.md and docs/ are what `make docs` makes from the committed
artefacts (reports/*/results.parquet, bench/results/*.md) and from the code's declarations
(argparse, the parameter dataclasses); a planted wrong number fails the check."""
import re
import shutil
import sys
from pathlib import Path

import pytest

from ssct_drjit.cli import build_parser
from ssct_drjit.report import docs

ROOT = Path(__file__).resolve().parents[1]


def _python_of_cli_page() -> str:
    m = re.search(re.escape(docs.CLI_PYTHON_LINE) + r"(\d+\.\d+)", (ROOT / "docs" / "cli.md").read_text())
    return m.group(1) if m else "?"


def test_the_generated_docs_match_the_committed_artefacts():
    bad = docs.stale(ROOT, build_parser)
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    if bad == ["docs/cli.md"] and _python_of_cli_page() != here:
        pytest.skip(f"docs/cli.md was made with Python {_python_of_cli_page()}'s argparse, this is {here}: "
                    "its help layout differs (every other page matched)")
    assert not bad, f"stale, run `make docs`: {bad}"


def test_every_block_is_used_and_the_readme_carries_the_answer():
    used = {m.group("name") for p in docs._pages(ROOT) for m in docs.MARK.finditer(p.read_text())}
    assert set(docs.BLOCKS) <= used, f"blocks no page uses: {set(docs.BLOCKS) - used}"
    readme = (ROOT / "README.md").read_text()
    assert "<!-- generated: answer -->" in readme and "| alpha |" in readme


def _copy(tmp_path) -> Path:
    root = tmp_path / "repo"
    for d in ("docs", "reports", "bench/results"):
        shutil.copytree(ROOT / d, root / d)
    shutil.copy(ROOT / "README.md", root / "README.md")
    return root


def test_a_planted_wrong_number_fails(tmp_path):
    root = _copy(tmp_path)
    text = (root / "README.md").read_text()
    start = text.index("<!-- generated: answer -->")
    row = re.search(r"\| 0\.1 \| (\d+) \| \d+ \|", text[start:])          # alpha 0.1: its frame count
    wrong = text[:start + row.start(1)] + ("99" if row.group(1) != "99" else "11") + text[start + row.end(1):]
    (root / "README.md").write_text(wrong)
    assert any(b.startswith("README.md (block answer") for b in docs.stale(root, build_parser))
    perf = root / "docs" / "performance.md"
    perf.write_text(perf.read_text().replace("| 512x384 mip |", "| 512x384 mip | 1 |", 1))
    assert any(b.startswith("docs/performance.md (block frame-time") for b in docs.stale(root, build_parser))
    docs.write(root, build_parser)
    assert [b for b in docs.stale(root, build_parser) if b != "docs/cli.md"] == []


def test_an_artefact_change_shows_in_the_check(tmp_path):
    """A new bench result makes its copy stale: the docs follow the artefact, not memory."""
    root = _copy(tmp_path)
    f = root / "bench" / "results" / "dry_run.md"
    f.write_text(f.read_text() + "\none more line\n")
    assert any("block dry-run" in b for b in docs.stale(root, build_parser))


def test_an_unknown_block_is_a_one_line_error(tmp_path):
    from ssct_drjit import SSCTError
    root = _copy(tmp_path)
    (root / "docs" / "x.md").write_text("<!-- generated: nope -->\n<!-- end: nope -->\n")
    with pytest.raises(SSCTError, match="unknown generated block 'nope'"):
        docs.stale(root, build_parser)


def test_the_methods_counts_follow_the_pareto_table(tmp_path):
    """bench/README's counts are made from methods/pareto.csv: making SSCT + probe worse than
    Mitsuba on one frame it beat Mitsuba on takes one frame from its count and names the frame."""
    import pandas as pd
    root = _copy(tmp_path)
    csv = root / "bench" / "results" / "methods" / "pareto.csv"
    df = pd.read_csv(csv)
    row = next(line for line in docs.methods_counts(root).splitlines() if "SSCT mip + probe beats Mitsuba" in line)
    n = int(re.search(r"\| (\d+) of 20", row).group(1))
    cell = row.split("|")[2]
    beaten = [f for f, d in df[df["mask"] == "glossy"].groupby(["scene", "roughness"])
              if (f"{f[0]} {f[1]:g}" in cell) == ("(only on" in cell)]
    scene, alpha = beaten[0]
    worse = (df.scene == scene) & (df.roughness == alpha) & (df.series == "SSCT mip + probe")
    df.loc[worse, "relmse"] = 1e3
    df.to_csv(csv, index=False)
    row = next(line for line in docs.methods_counts(root).splitlines() if "SSCT mip + probe beats Mitsuba" in line)
    assert f"| {n - 1} of 20" in row and f"{scene} {alpha:g}" in row.split("|")[2]


def test_every_repository_path_the_docs_name_exists():
    """A path in backticks (`ssct_drjit/...`, `bench/...`, `tests/...`) in README.md, docs/,
    ssct_drjit/README.md or bench/README.md names a file or folder of the repository (moves
    left three stale ones behind)."""
    root = ROOT
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md")), root / "ssct_drjit" / "README.md",
             root / "bench" / "README.md"]
    named = [(f.name, m.group(1)) for f in pages
             for m in re.finditer(r"`((?:ssct_drjit|bench|tests)/[\w./-]*[\w/])`", f.read_text())]
    assert len(named) > 50
    missing = [(page, p) for page, p in named if not any(c in p for c in "*<>{") and not (root / p).exists()]
    assert not missing, missing
