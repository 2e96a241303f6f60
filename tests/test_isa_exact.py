"""The tracer's kernels give the same bits under every LLVM target: they contain no approximate
instruction and no fast-math flag (checked on their IR), and a case of each kind traced under
each target this CPU runs is bitwise the stored one (ssct_drjit/base/exact.py says why it holds)."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

# the kernels of `target_probe.run()` (one case of each method, pre-filter, march, the probe's
# convolution, two layers) as Dr.Jit prints their LLVM IR, in a fresh process (frozen functions
# record, and so compile, there)
IR_CHILD = """
import ssct_drjit
ssct_drjit.use_variant()
import drjit as dr
dr.set_flag(dr.JitFlag.PrintIR, True)
from ssct_drjit.ci.target_probe import run
run()
"""


@pytest.fixture(scope="module")
def kernel_ir():
    r = subprocess.run([sys.executable, "-c", IR_CHILD], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout + r.stderr


def test_the_kernels_use_no_approximate_instruction(kernel_ir):
    kernels = re.findall(r"^define void @drjit_", kernel_ir, re.M)
    assert len(kernels) >= 50, "the IR of the traced cases was not seen"
    intrinsics = set(re.findall(r"@llvm\.[A-Za-z0-9_.]+", kernel_ir))
    approximate = sorted(i for i in intrinsics if "rsqrt" in i or "rcp" in i)
    assert not approximate, f"approximate instructions in the kernels: {approximate}"
    # target-specific intrinsics are where instruction sets differ; the kernels need none
    assert not sorted(i for i in intrinsics if i.startswith("@llvm.x86.")), intrinsics


def test_no_float_operation_carries_a_fast_math_flag(kernel_ir):
    """Without `fast`/`contract`/`afn`/`arcp`/`reassoc` LLVM may neither fuse `a * b + c` into
    an FMA nor swap a division for a reciprocal: what each target does to the same IR is IEEE."""
    ops = re.findall(r"= (fadd|fsub|fmul|fdiv|frem|fneg)((?: [a-z]+)*) <", kernel_ir)
    assert len(ops) > 1000
    flagged = sorted({f"{op}{flags}" for op, flags in ops if flags.strip()})
    assert not flagged, flagged


def test_the_package_calls_no_approximate_drjit_function():
    """`dr.rsqrt` and `dr.normalize` (which uses it) compile to the CPU's approximation:
    the package uses `exact.rsqrt` / `exact.normalize` instead."""
    found = []
    for path in sorted((ROOT / "ssct_drjit").rglob("*.py")):
        if path.name == "exact.py":
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"\bdr\.(rsqrt|normalize)\(", line):
                found.append(f"{path.relative_to(ROOT)}:{i}")
    assert not found, found


@pytest.mark.slow
def test_each_kind_of_case_is_bitwise_the_same_under_every_target():
    """The probe's cases traced under each other target this CPU runs (a fresh process each)
    against this process's outputs: every channel bitwise equal (measured here: all 173 golden
    cases, under avx2, avx2-w4, avx2-w16 and sse42-fma)."""
    import ssct_drjit
    from ssct_drjit.ci import golden
    from ssct_drjit.base import llvm_target
    from ssct_drjit.ci.target_probe import PROBE_CASES
    ssct_drjit.use_variant()
    chosen = [c for c in golden.cases() if c.id in PROBE_CASES]
    here = {c.id: golden.trace_case(c) for c in chosen}
    others = llvm_target.usable([t for t in llvm_target.available() if t not in ("host", llvm_target.requested())])
    if not others:
        pytest.skip("this CPU runs no LLVM target but its own")
    for t in others:
        theirs = golden._target_outputs(t, chosen, golden.inputs_file())
        for cid, out in here.items():
            for ch in golden.CHANNELS:
                assert np.array_equal(out[ch], theirs[cid][ch], equal_nan=True), (t, cid, ch)
