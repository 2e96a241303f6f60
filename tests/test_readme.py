"""The Python examples of docs/api.md run as written."""
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def test_the_python_example_runs(capsys):
    text = README.read_text()
    section = text[text.index("## Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert "from ssct_drjit import" in code and len(code.strip().splitlines()) <= 8
    exec(compile(code, str(README), "exec"), {})
    out = capsys.readouterr().out
    assert "relmse" in out and "flip-hdr" in out


@pytest.mark.slow       # the README's example renders a reference and a probe (14 s): `make test-all` (CI) runs it
def test_the_probe_and_sssr_example_runs(capsys):
    """The second block of the Python section continues the first (same names)."""
    text = README.read_text()
    section = text[text.index("## Python"):]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 2 and "render_probe" in blocks[1]
    scope = {}
    exec(compile(blocks[0], str(README), "exec"), scope)
    exec(compile(blocks[1], str(README), "exec"), scope)
    last = capsys.readouterr().out.strip().splitlines()[-1].split()
    assert len(last) == 2 and all(float(v) > 0 for v in last)
