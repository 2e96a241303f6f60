"""What a masked gather costs on this CPU against the share of its lanes that are active: 8
gathers over 2^21 lanes from a 4 MiB array, median of 5 evaluations per share.

    python bench/masked_gather.py

Where LLVM has no fast gather for the CPU (AMD Zen), it scalarises masked gathers: the cost
then follows the active lanes, and a branch that no lane of a SIMD packet takes costs ~nothing
(both shown here). Prints a Markdown table with the CPU and the load average.
"""
import numpy as np

from _common import header
import ssct_drjit

ssct_drjit.use_variant()
import drjit as dr  # noqa: E402

from ssct_drjit.base.timing import load_1min, median, warm  # noqa: E402

Float, UInt32, Bool = dr.llvm.Float, dr.llvm.UInt32, dr.llvm.Bool
N, M = 1 << 21, 1 << 20
rng = np.random.default_rng(0)
src = Float(rng.random(M, dtype=np.float32))
idx = UInt32(rng.integers(0, M, N, dtype=np.uint32))


def gathers(mask):
    acc = Float(0)
    for k in range(8):
        acc += dr.gather(Float, src, (idx + k * 977) & (M - 1), mask)
    return acc


def timed(fn, mask) -> float:
    """Median wall seconds of 5 evaluations after a first (compiling) one."""
    return median(warm(lambda: dr.eval(fn(mask)), 5, kernels=False)[1])


@dr.syntax
def branch(mask):
    acc = Float(0)
    if mask:
        acc = gathers(mask)
    return acc


load0 = load_1min()
rows = []
for share in (1.0, 0.5, 0.1, 0.0):
    mask = Bool(rng.random(N) < share)
    dr.eval(mask)
    rows.append((share, timed(gathers, mask), timed(branch, mask)))
print(header("masked_gather", [], load0, load_1min(), simd=True) + "\n")
print("| active lanes | 8 masked gathers (ms) | the same under a branch (ms) |\n|---|---|---|")
for share, g, b in rows:
    print(f"| {share:.0%} | {1e3 * g:.1f} | {1e3 * b:.1f} |")
