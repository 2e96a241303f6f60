"""Find a libLLVM that Dr.Jit's LLVM backend can use, before drjit is imported.

Dr.Jit 1.5 refuses LLVM 14 and aborts inside LLVM 15 ("Cannot select ... fminimum")
on Debian's build, so only major versions >= 16 are accepted, newest first.
"""
from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterable, Mapping

ENV_VAR = "DRJIT_LIBLLVM_PATH"
MIN_MAJOR = 16

SEARCH_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/usr/lib/llvm-*/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
)

HOW_TO_FIX = (
    "Dr.Jit's LLVM backend needs libLLVM >= 16 and none was found: run "
    "`apt-get install -y libllvm19` (Debian/Ubuntu) or set "
    f"{ENV_VAR}=/path/to/libLLVM.so."
)

_VERSION_PATTERNS = (
    re.compile(r"libLLVM-(\d+)(?:\.\d+)*\.(?:so|dylib)(?:\.\d+)*$"),
    re.compile(r"libLLVM\.so\.(\d+)(?:\.\d+)*$"),
    re.compile(r"libLLVM\.(\d+)(?:\.\d+)*\.dylib$"),
    re.compile(r"/llvm-(\d+)/lib/libLLVM\.(?:so|dylib)$"),
)


class LLVMNotFound(RuntimeError):
    """No usable libLLVM: the message says what to install."""


def llvm_major(path: str) -> int | None:
    """Major LLVM version encoded in a library file name, or None if unknown."""
    for pattern in _VERSION_PATTERNS:
        m = pattern.search(path)
        if m:
            return int(m.group(1))
    return None


def candidates(search_dirs: Iterable[str] = SEARCH_DIRS) -> list[str]:
    """All libLLVM files with a known major >= MIN_MAJOR, newest first."""
    found: dict[str, int] = {}
    for pattern_dir in search_dirs:
        for d in glob.glob(pattern_dir):
            for f in glob.glob(os.path.join(d, "libLLVM*")):
                major = llvm_major(f)
                if major is not None and major >= MIN_MAJOR and os.path.isfile(f):
                    found[f] = major
    # newest major first; within one major prefer the shortest (unversioned) name
    return sorted(found, key=lambda f: (-found[f], len(f), f))


def select_libllvm(env: Mapping[str, str] | None = None,
                   search_dirs: Iterable[str] = SEARCH_DIRS) -> str:
    """Path Dr.Jit should load: the user's DRJIT_LIBLLVM_PATH if set, else the newest >= 16.

    Raises LLVMNotFound with one sentence saying what to install.
    """
    env = os.environ if env is None else env
    user = env.get(ENV_VAR)
    if user:
        if not os.path.isfile(user):
            raise LLVMNotFound(f"{ENV_VAR}={user} does not exist; {HOW_TO_FIX}")
        return user
    found = candidates(search_dirs)
    if not found:
        raise LLVMNotFound(HOW_TO_FIX)
    return found[0]


def configure(env: dict[str, str] | None = None,
              search_dirs: Iterable[str] = SEARCH_DIRS) -> str | None:
    """Set DRJIT_LIBLLVM_PATH in `env` (os.environ) when unset. Returns the path or None."""
    env = os.environ if env is None else env
    try:
        path = select_libllvm(env, search_dirs)
    except LLVMNotFound:
        return None
    env.setdefault(ENV_VAR, path)
    return path
