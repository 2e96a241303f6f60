"""Reproducer for an LLVM abort seen on an AMD Zen 5 (AVX-512): under `avx2-w16` (AVX2
instructions at AVX-512's width 16) compiling `probe/filter.py` `prefilter_probe`'s GGX
convolution kills the process with "LLVM ERROR: Do not know how to split the result of this
operator!" (type legalisation; valid IR must never do that, so it is an LLVM or Dr.Jit bug).

This convolves a synthetic 16x32 probe (no Mitsuba scene, no file) under each target given, each
in a fresh process with an empty kernel cache, says per target whether LLVM aborted, and writes the kernels' LLVM IR as Dr.Jit
emitted them (bench/results/llvm_w16_split/<target>.ll, outcomes in README.md there) for a bug
report. Where the process
runs, the IR is what a CPU that aborts would be given too, except for what Dr.Jit derives from the
host (compare the files of the two machines).

    python bench/llvm_w16_split.py [TARGET ...]     (default: avx2-w16, where this CPU runs it)
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile

from _common import RESULTS, ROOT

OUT = RESULTS / "llvm_w16_split"

CHILD = """
import numpy as np
import ssct_drjit
ssct_drjit.use_variant()
import drjit as dr
from ssct_drjit.base import llvm_target
from ssct_drjit.probe.bake import Probe
from ssct_drjit.probe.filter import prefilter_probe
rng = np.random.default_rng(0)
probe = Probe(radiance=rng.random((16, 32, 3), dtype=np.float32),
              distance=np.full((16, 32), 5.0, np.float32), position=np.zeros(3))
dr.set_flag(dr.JitFlag.PrintIR, True)
prefilter_probe(probe, samples=64)
print("RAN under", llvm_target.describe())
"""


def run(target: str) -> tuple[str, str]:
    """(outcome line, the kernels' IR) of the convolution under `target`, in a fresh process."""
    with tempfile.TemporaryDirectory() as home:     # an empty ~/.drjit: LLVM compiles, no cached kernel
        r = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, cwd=ROOT,
                           env={**os.environ, "SSCT_LLVM_TARGET": target, "HOME": home})
    text = r.stdout + r.stderr
    ir = "\n\n".join(m.group(0) for m in re.finditer(r"^define void @drjit_.*?^}", text, re.M | re.S))
    llvm = next((ln for ln in text.splitlines() if ln.startswith("LLVM ERROR")), None)
    if r.returncode == 0:
        return "ran: " + next(ln for ln in text.splitlines() if ln.startswith("RAN under")), ir
    if llvm:
        return f"ABORTED (exit {r.returncode}): {llvm}", ir
    return f"failed (exit {r.returncode}): {text.strip().splitlines()[-1] if text.strip() else 'no output'}", ir


def main(argv=None) -> int:
    from ssct_drjit.base import llvm_target
    targets = (argv if argv is not None else sys.argv[1:]) or ["avx2-w16"]
    here = llvm_target.available()
    OUT.mkdir(parents=True, exist_ok=True)
    import ssct_drjit
    from ssct_drjit.ci.case_inputs import cpu_model
    ssct_drjit.use_variant()
    lines = [f"`python bench/llvm_w16_split.py {' '.join(targets)}` on {cpu_model()}, LLVM's host CPU {llvm_target.current()[0]} "
             f"(flags: {', '.join(sorted(f for f in llvm_target.host_flags() if f.startswith('avx512')) or ['no avx512'])})", ""]
    aborted = 0
    for t in targets:
        if t not in here:
            lines.append(f"- {t}: skipped, this CPU cannot run it (it runs {', '.join(here)})")
        else:
            line, ir = run(t)
            (OUT / f"{t}.ll").write_text(ir + "\n")
            lines.append(f"- {t}: {line}; {ir.count('define void')} kernel(s), IR in {t}.ll")
            aborted += line.startswith("ABORTED")
        print(lines[-1])
    (OUT / "README.md").write_text("\n".join(lines) + "\n")
    return 1 if aborted else 0


if __name__ == "__main__":
    sys.exit(main())
