"""The README's Python example runs as written (issue 13)."""
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_python_example_runs(capsys):
    text = README.read_text()
    section = text[text.index("## Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert "from ssct_drjit import" in code and len(code.strip().splitlines()) <= 8
    exec(compile(code, str(README), "exec"), {})
    out = capsys.readouterr().out
    assert "relmse" in out and "flip-hdr" in out
