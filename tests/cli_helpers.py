"""Running `ssct` as a user does (a subprocess), and the one-line error contract."""
import subprocess
import sys


def run_cli(*args, cwd, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "ssct_drjit.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(result, match, folder=None):
    """Exit status 2, one line on stderr containing `match`, no traceback, nothing written."""
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in result.stderr, result.stderr
    if folder is not None:
        assert list(folder.iterdir()) == [], "a failed command left files behind"
