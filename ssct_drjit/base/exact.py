"""Vector operations whose results do not depend on the CPU's instruction set.

Dr.Jit's LLVM backend compiles `dr.rsqrt` (and `dr.normalize`, which uses it) to the CPU's
approximate reciprocal square root plus one Newton step: `rsqrtps` on SSE/AVX, `vrsqrt14ps` on
AVX-512, whose results differ in the last bits, so a ray direction, and through it a hit
decided by one depth comparison, moved between CPUs. Everything else the kernels use is IEEE
correctly rounded on every x86-64 target: `+ - * /`, `dr.sqrt`, explicit `dr.fma`, min/max,
floor, gathers, and Dr.Jit's polynomial `sin`/`cos`/`exp`/`log` (made of those); Dr.Jit emits
no fast-math flags, so LLVM contracts no `a * b + c` into an FMA on its own (measured:
tests/test_isa_exact.py). The kernels use the two functions below instead of Dr.Jit's, so
their outputs are bitwise the same under every LLVM target and vector width.
"""
from __future__ import annotations


def rsqrt(x):
    """1 / sqrt(x), correctly rounded twice (a division and a square root)."""
    import drjit as dr
    return 1.0 / dr.sqrt(x)


def normalize(v):
    """v / |v|, with |v|^2 summed as (x x + y y) + z z (the numpy twins' order, no FMA); NaN
    for a zero vector, as `dr.normalize`."""
    import drjit as dr
    return v / dr.sqrt((v.x * v.x + v.y * v.y) + v.z * v.z)
