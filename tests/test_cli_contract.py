"""The command line's contract beyond single commands: `--version`, -o refused before any work
when it names the wrong kind of path, a scene Mitsuba cannot load reported before any progress
bar, a closed pipe ending quietly, one spelling per concept."""
import subprocess
import sys
from pathlib import Path

from cli_helpers import assert_one_line_error, run_cli
from sweep_configs import write_sweep

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "bench" / "configs" / "tiny.toml"


def test_version():
    from ssct_drjit import __version__
    r = run_cli("--version", cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == f"ssct-eval {__version__}"


def test_an_output_that_is_a_file_is_refused_before_any_work(tmp_path):
    f = tmp_path / "taken"
    f.write_text("x")
    for args in (["run", "spheres"], ["sweep", str(TINY), "--dry-run"], ["sweep", str(TINY)], ["report", str(tmp_path)]):
        r = run_cli(*args, "-o", str(f), cwd=tmp_path, timeout=60)
        assert_one_line_error(r, f"-o {f}: is a file")
        assert "%|" not in r.stderr, r.stderr                    # no progress bar started
    r = run_cli("gbuffer", "spheres", "-o", str(tmp_path), cwd=tmp_path, timeout=60)
    assert_one_line_error(r, "is a folder; `ssct gbuffer` writes a file")


def test_a_scene_mitsuba_cannot_load_fails_before_any_bar(tmp_path):
    (tmp_path / "broken.xml").write_text('<scene version="3.0.0"><shape type="spherez"/></scene>')
    (tmp_path / "cut.xml").write_text('<scene version="3.0.0"><shape type="sphere">')
    write_sweep(tmp_path, filename="sweep.toml", name="b", grid={"scenes": ["broken.xml"], "roughness": [0.1], "res": ["16x12"]})
    cases = [(["run", "broken.xml", "-o", "out"], 'plugin of type "spherez"'),
             (["run", "cut.xml", "-o", "out"], "not valid XML"),
             (["run", "spheres", "--set", "nosuch.key=1", "-o", "out"], "unknown parameter 'nosuch.key'"),
             (["sweep", "sweep.toml", "-o", "res"], 'plugin of type "spherez"')]
    for args, match in cases:
        r = run_cli(*args, cwd=tmp_path, timeout=120)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        err = [ln for ln in r.stderr.replace("\r", "\n").splitlines() if ln.strip()]
        assert len(err) == 1 and match in err[0] and err[0].startswith("ssct: error:"), r.stderr
    assert not (tmp_path / "out").exists()


def test_a_closed_pipe_ends_quietly(tmp_path):
    """`ssct ... | head`: stdout's reader has gone (here: a pipe whose read end is closed)."""
    code = ("import os, sys; r, w = os.pipe(); os.close(r); os.dup2(w, 1); "
            "from ssct_drjit.cli import main; sys.exit(main(['scene', 'list']))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_one_spelling_per_concept():
    """The GBuffer's and the reference's seeds have one flag name in every command, and the
    commands that make one frame default to one resolution."""
    import argparse

    from ssct_drjit.cli import build_parser
    from ssct_drjit.pipeline import DEFAULT_RES
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name in ("gbuffer", "reference", "run", "export"):
        flags = {o for a in sub.choices[name]._actions for o in a.option_strings}
        assert "--seed" not in flags, name
        res = next(a for a in sub.choices[name]._actions if "--res" in a.option_strings)
        assert tuple(res.default) == DEFAULT_RES, (name, res.default)
    assert "--gbuffer-seed" in {o for a in sub.choices["gbuffer"]._actions for o in a.option_strings}
    assert "--reference-seed" in {o for a in sub.choices["reference"]._actions for o in a.option_strings}
