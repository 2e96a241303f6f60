"""`make llvm`: an installed libLLVM 16+ is found whichever name it has, and apt-get runs only
when none is (a fake apt-get on PATH records any call)."""
from __future__ import annotations

import glob
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _make_llvm(tmp_path, *args, **env):
    fake = tmp_path / "bin"
    fake.mkdir(exist_ok=True)
    calls = tmp_path / "apt-calls"
    (fake / "apt-get").write_text(f"#!/bin/sh\necho \"$@\" >> {calls}\n")
    (fake / "apt-get").chmod(0o755)
    full = {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}
    full.update(PATH=f"{fake}:{os.environ['PATH']}", **env)
    r = subprocess.run(["make", "-s", "-C", str(ROOT), "llvm", *args], env=full, capture_output=True, text=True, timeout=60)
    return r, calls.read_text() if calls.exists() else ""


def _installed():
    out = subprocess.run(["make", "-s", "-C", str(ROOT), "-p", "-n", "llvm"], capture_output=True, text=True).stdout
    globs = next(ln.split("=", 1)[1] for ln in out.splitlines() if ln.startswith("LLVM_GLOBS"))
    return [f for g in globs.split() for f in glob.glob(g)]


@pytest.mark.skipif(shutil.which("make") is None, reason="no `make` on this machine")
def test_an_installed_libllvm_means_no_apt_get(tmp_path):
    found = _installed()
    if not found:
        pytest.skip("no libLLVM >= 16 installed here (make llvm would install one)")
    r, calls = _make_llvm(tmp_path)
    assert r.returncode == 0 and "libLLVM >= 16 found" in r.stdout, r.stdout + r.stderr
    assert calls == "", f"apt-get was called: {calls}"


@pytest.mark.skipif(shutil.which("make") is None, reason="no `make` on this machine")
def test_drjit_libllvm_path_counts_as_installed(tmp_path):
    lib = tmp_path / "libLLVM-custom.so"
    lib.write_bytes(b"")
    r, calls = _make_llvm(tmp_path, DRJIT_LIBLLVM_PATH=str(lib))
    assert r.returncode == 0 and f"found: {lib}" in r.stdout and calls == ""


@pytest.mark.skipif(shutil.which("make") is None, reason="no `make` on this machine")
def test_without_a_libllvm_root_installs_libllvm19_and_others_are_told_how(tmp_path):
    """No libLLVM 16+ (the globs point nowhere): as root, apt-get installs libllvm19 (the fake
    records it); otherwise `make llvm` fails saying what to install."""
    r, calls = _make_llvm(tmp_path, f"LLVM_GLOBS={tmp_path}/none/libLLVM*.so")
    if os.geteuid() == 0:
        assert r.returncode == 0, r.stdout + r.stderr
        assert calls.splitlines() == ["update -qq", "install -y -qq libllvm19"], calls
    else:
        assert r.returncode != 0 and "sudo apt-get install -y libllvm19" in r.stdout + r.stderr and calls == ""
