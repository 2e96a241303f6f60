"""Disk errors are one line and exit 2, never a traceback or a half-written file: a read-only
output folder (refused before any work), a read-only or full reference cache (the reference is
used, not cached, and no partial entry stays), a full output disk (no truncated file). Real
read-only and full file systems are tmpfs mounts (root only: skipped elsewhere); the error
paths themselves are also checked with injected errors, everywhere."""
from __future__ import annotations

import errno
import os
import subprocess
from pathlib import Path

import pytest

import cli_helpers

ENV = {**os.environ, "CI": "1"}          # no progress bars: stderr holds only what is said


def run_cli(*args, cwd):
    return cli_helpers.run_cli(*args, cwd=cwd, env=ENV)

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["spheres", "--res", "16x12"]
REF = ["--spp-max", "256", "--spp-batch", "16", "--target-rel-error", "0.5", "--full-spp", "0"]


def _mount(path: Path, size: str, readonly: bool = False):
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    return path


def _ro(path: Path):
    subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)


@pytest.fixture
def mounts(tmp_path):
    made = []

    def make(name, size="100k"):
        made.append(_mount(tmp_path / name, size))
        return made[-1]
    yield make
    for m in reversed(made):
        subprocess.run(["umount", "-l", str(m)], capture_output=True)


def _one_line(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert all(w in lines[0] for w in words), lines[0]


def test_a_read_only_output_folder_is_refused_before_any_work(mounts, tmp_path):
    out = mounts("ro-out")
    _ro(out)
    r = run_cli("gbuffer", *SMALL, "-o", str(out / "g.exr"), cwd=tmp_path)
    _one_line(r, "not writable")
    r = run_cli("run", *SMALL, "-o", str(out / "run"), cwd=tmp_path)
    _one_line(r, "not writable")


def test_a_read_only_cache_costs_only_the_caching(mounts, tmp_path):
    cache = mounts("ro-cache")
    _ro(cache)
    r = run_cli("reference", *SMALL, *REF, "--cache-dir", str(cache), "-o", str(tmp_path / "ref"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "is used but not cached" in r.stderr, r.stderr
    assert (tmp_path / "ref" / "reference.exr").is_file()


def test_a_full_cache_leaves_no_partial_entry(mounts, tmp_path):
    cache = mounts("full-cache", "24k")
    r = run_cli("reference", "spheres", "--res", "64x48", *REF, "--cache-dir", str(cache),
                "-o", str(tmp_path / "ref"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "No space left on device" in r.stderr, r.stderr
    assert not [p for p in cache.rglob("*") if ".tmp" in p.name], list(cache.rglob("*"))
    assert (tmp_path / "ref" / "reference.exr").is_file()


def test_a_full_output_disk_is_one_line_and_leaves_no_truncated_file(mounts, tmp_path):
    out = mounts("full-out", "60k")
    r = run_cli("run", "spheres", "--res", "64x48", *REF, "--cache-dir", str(tmp_path / "cache"),
                "-o", str(out / "run"), cwd=tmp_path)
    _one_line(r, "No space left on device", str(out / "run"))
    assert ".tmp" not in r.stderr                 # the file it was writing, not its temporary name
    import imageio.v3 as iio
    for p in (out / "run").rglob("*"):
        assert ".tmp" not in p.name, p
        if p.suffix == ".png":
            iio.imread(p)                 # whole, or not there
        if p.suffix == ".exr":
            from ssct_drjit.base.exr import read_exr
            read_exr(p)


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC, errno.EACCES])
def test_disk_errors_anywhere_are_one_line(code, monkeypatch, capsys, tmp_path):
    """An OSError of the disk raised deep inside a command (injected): exit 2, one line."""
    from ssct_drjit import cli
    from ssct_drjit.cli import stages

    def fail(args):
        raise OSError(code, os.strerror(code), str(tmp_path / "x.exr"))
    monkeypatch.setattr(stages, "cmd_scene_list", fail, raising=False)
    parser_main = cli.main
    import argparse
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args",
                        lambda self, argv=None: argparse.Namespace(command="scene", output=None, methods=[], func=fail))
    assert parser_main([]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and os.strerror(code) in err[0] and "x.exr" in err[0], err


def test_a_cache_write_error_warns_and_cleans(monkeypatch, tmp_path, capsys, mi):
    """get_reference: a save that fails (injected ENOSPC) leaves no entry, warns once, and the
    reference is returned; a stale entry of a dead writer is removed at the next save."""
    from ssct_drjit.reference import storage
    from ssct_drjit.reference.params import ReferenceParams
    from ssct_drjit.scenes import load_scene
    from ssct_drjit.gbuffer import render_gbuffer
    loaded = load_scene("spheres", {}, 0.2)
    g = render_gbuffer(loaded, 16, 12, direct_spp=1, albedo_spp=4)
    p = ReferenceParams(spp_max=64, spp_batch=16, min_batches=2, target_rel_error=0.5, full_spp=0)
    dead = subprocess.Popen(["true"])
    dead.wait()
    real = storage.save_reference

    def full(ref, out):
        real(ref, out)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out))
    monkeypatch.setattr(storage, "save_reference", full)
    ref, cached = storage.get_reference(loaded, g, p, cache_dir=tmp_path)
    assert not cached and ref.radiance.shape == (12, 16, 3)
    assert "No space left on device; this reference is used but not cached" in capsys.readouterr().err
    assert not [q for q in tmp_path.rglob("*") if ".tmp" in q.name]
    monkeypatch.setattr(storage, "save_reference", real)
    key = storage.cache_key(g, p)
    from ssct_drjit.base import keys
    folder = keys.location("reference", key, tmp_path)
    stale = folder.with_name(folder.name + f".tmp{dead.pid}")
    stale.mkdir(parents=True)
    (stale / "reference.exr").write_bytes(b"partial")
    storage.get_reference(loaded, g, p, cache_dir=tmp_path)
    assert not stale.exists() and keys.is_cached("reference", key, tmp_path)
