"""libLLVM selection: newest >= 16, the user's variable wins, one clear sentence otherwise."""
import pytest

from ssct_drjit.base import _llvm


def _touch(d, *names):
    for n in names:
        (d / n).write_bytes(b"")


def test_picks_newest_supported(tmp_path):
    _touch(tmp_path, "libLLVM-14.so", "libLLVM-15.so.1", "libLLVM-17.so", "libLLVM.so.19.1", "libLLVM-19.so")
    got = _llvm.select_libllvm(env={}, search_dirs=[str(tmp_path)])
    assert got == str(tmp_path / "libLLVM-19.so")


def test_rejects_14_and_15(tmp_path):
    _touch(tmp_path, "libLLVM-14.so", "libLLVM-15.so", "libLLVM-15.so.1")
    with pytest.raises(_llvm.LLVMNotFound, match="apt-get install -y libllvm19"):
        _llvm.select_libllvm(env={}, search_dirs=[str(tmp_path)])


def test_user_variable_wins(tmp_path):
    _touch(tmp_path, "libLLVM-19.so", "mine.so")
    env = {_llvm.ENV_VAR: str(tmp_path / "mine.so")}
    assert _llvm.select_libllvm(env=env, search_dirs=[str(tmp_path)]) == str(tmp_path / "mine.so")


def test_user_variable_missing_file(tmp_path):
    with pytest.raises(_llvm.LLVMNotFound, match="does not exist"):
        _llvm.select_libllvm(env={_llvm.ENV_VAR: str(tmp_path / "nope.so")}, search_dirs=[])


def test_configure_sets_variable_only_when_unset(tmp_path):
    _touch(tmp_path, "libLLVM-18.so", "custom.so")
    dirs = [str(tmp_path)]
    env = {}
    assert _llvm.configure(env, dirs) == str(tmp_path / "libLLVM-18.so")
    assert env[_llvm.ENV_VAR] == str(tmp_path / "libLLVM-18.so")
    env2 = {_llvm.ENV_VAR: str(tmp_path / "custom.so")}
    _llvm.configure(env2, dirs)
    assert env2[_llvm.ENV_VAR] == str(tmp_path / "custom.so")
    env3 = {}
    assert _llvm.configure(env3, [str(tmp_path / "empty")]) is None and _llvm.ENV_VAR not in env3


@pytest.mark.parametrize("name,major", [("libLLVM-19.so", 19), ("libLLVM.so.17.0.6", 17),
                                        ("libLLVM-15.so.1", 15), ("/usr/lib/llvm-18/lib/libLLVM.so", 18),
                                        ("libLLVM.dylib", None)])
def test_version_parsing(name, major):
    assert _llvm.llvm_major(name) == major


def test_this_machine_is_configured():
    import os
    path = os.environ.get(_llvm.ENV_VAR)
    assert path and os.path.isfile(path), path
    major = _llvm.llvm_major(path)
    assert major is None or major >= _llvm.MIN_MAJOR, path


# --------------------------------------------------------------------------- LLVM targets

def test_target_names_and_errors():
    from ssct_drjit import SSCTError
    from ssct_drjit.base import llvm_target
    assert llvm_target.parse("host") is None
    assert llvm_target.parse("avx2").width == 8 and llvm_target.parse("avx2-w4").width == 4
    t = llvm_target.parse("znver3:+avx2,+fma:8")
    assert (t.cpu, t.features, t.width) == ("znver3", "+avx2,+fma", 8)
    for bad in ("avx9", "znver3:+avx2:7", "::8"):
        with pytest.raises(SSCTError, match=r"\$SSCT_LLVM_TARGET="):
            llvm_target.parse(bad)
    assert llvm_target.available({"avx2", "fma"}) == ["host", "avx2", "avx2-w4", "avx2-w16"]
    assert llvm_target.available(set()) == ["host"]


@pytest.mark.parametrize("name", ["avx2-w4", "avx2-w16", "sse42-fma"])
def test_a_named_target_compiles_the_kernels(name):
    """$SSCT_LLVM_TARGET reaches Dr.Jit before the first kernel, and kernels run under it."""
    import subprocess
    import sys
    from ssct_drjit.base import llvm_target
    if name not in llvm_target.available():
        pytest.skip(f"this CPU cannot run target {name}")
    code = ("import ssct_drjit, drjit as dr; ssct_drjit.use_variant()\n"
            "from ssct_drjit import llvm_target; import mitsuba as mi\n"
            "x = dr.arange(mi.Float, 37); print(llvm_target.describe(), dr.sum(dr.sqrt(x) * x)[0])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**__import__("os").environ, "SSCT_LLVM_TARGET": name})
    assert r.returncode == 0, r.stderr[-2000:]
    want = llvm_target.parse(name)
    assert r.stdout.startswith(f"{name} ({want.cpu}, width {want.width})"), r.stdout
    import numpy as np
    got = float(r.stdout.split()[-1])
    assert np.isclose(got, float((np.sqrt(np.arange(37.0)) * np.arange(37.0)).sum()), rtol=1e-5)


def test_a_target_this_cpu_lacks_is_refused_in_one_line(monkeypatch):
    from ssct_drjit import SSCTError
    from ssct_drjit.base import llvm_target
    monkeypatch.setattr(llvm_target, "host_flags", lambda: {"sse4_2"})
    monkeypatch.setattr(llvm_target, "_applied", None)       # as in a process that set no target yet
    with pytest.raises(SSCTError, match="this CPU lacks avx2, fma"):
        llvm_target.apply("avx2")


def test_a_target_whose_kernels_abort_llvm_is_skipped_with_its_reason(monkeypatch):
    """A target whose probe process aborts (as LLVM does on a Zen 5 for avx2-w16: "Do not know
    how to split the result of this operator!") is left out of `usable()` with one line naming
    it and the abort; the process asking survives."""
    import sys
    from ssct_drjit.base import llvm_target
    monkeypatch.setattr(llvm_target, "_PROBED", {})
    monkeypatch.setattr(llvm_target, "_REPORTED", set())
    abort = ("import os, sys; print('LLVM ERROR: Do not know how to split the result of this operator!', "
             "file=sys.stderr); sys.stderr.flush(); os.abort()")
    monkeypatch.setattr(llvm_target, "_probe_argv", lambda: (sys.executable, "-c", abort))
    lines, skipped = [], {}
    assert llvm_target.usable(["host"], report=lines.append, skipped=skipped) == []
    assert lines == ["skipped target host: the process was killed by SIGABRT: "
                     "LLVM ERROR: Do not know how to split the result of this operator!"]
    assert skipped == {"host": lines[0].split(": ", 1)[1]}
    assert llvm_target.usable(["host"], report=lines.append) == [] and len(lines) == 1   # said once
    monkeypatch.setattr(llvm_target, "_probe_argv", lambda: (sys.executable, "-c", "raise SystemExit('no FMA')"))
    assert llvm_target.probe("avx2-w4") == "exit 1: no FMA"


def test_the_probe_runs_every_kind_of_kernel_under_this_cpus_target():
    """The real probe: `target_probe` traces one case of each kind in a fresh process."""
    import subprocess
    import sys
    from ssct_drjit.base import llvm_target
    assert llvm_target.probe(llvm_target.requested()) is None
    r = subprocess.run([sys.executable, "-m", "ssct_drjit.ci.target_probe"], capture_output=True, text=True)
    from ssct_drjit.ci.target_probe import PROBE_CASES
    assert r.returncode == 0 and r.stdout.startswith(f"{len(PROBE_CASES)} cases under "), r.stderr[-2000:]
