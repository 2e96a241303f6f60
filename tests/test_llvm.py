"""libLLVM selection: newest >= 16, the user's variable wins, one clear sentence otherwise."""
import pytest

from ssct_drjit import _llvm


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
