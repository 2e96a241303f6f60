"""Level geometry of the pre-filter atlases, and `reduce_levels`, the one per-level 2x2 reduction.

An atlas holds every level of one channel in one flat Dr.Jit array, level after level,
row-major, the C components of a texel interleaved; sizes are (rows, columns) in texels and
offsets count texels from the atlas start. A pyramid (`level_sizes(mip_texel_size, ...)`) halves each
level, rounded up, down to 1x1 (`max_levels`): texel (i, j) of level k covers level-0 pixels
[j 2^k, (j + 1) 2^k) x [i 2^k, (i + 1) 2^k). The Gaussian stack keeps every slice at full size;
the Gaussian pyramid keeps slices 0 .. PYRAMID_FULL_SLICES - 1 at full size and slice k above
them on the grid of MIP level k - 2 (texels 2^(k-2) pixels wide: half its sigma).

`reduce_levels` builds a pyramid on the device: each texel of level k+1 reduces the in-bounds
texels of its 2x2 block of level k (2 or 1 of them on an odd last row or column). The MIP's
mean, the edge-aware MIP's cluster mean and the Hi-Z's minimum are its reductions. Sizes and
offsets enter the kernels as opaque values: one kernel serves every level and resolution.
"""
from __future__ import annotations

import math
from typing import Callable

from ..base.jit_types import jit_types


def max_levels(height: int, width: int) -> int:
    """Number of MIP levels down to 1x1: 1 + ceil(log2(max(h, w)))."""
    return 1 + math.ceil(math.log2(max(height, width, 1)))


PYRAMID_FULL_SLICES = 3      # Gaussian pyramid: slices kept at full size (sigma 0, 1, 2 pixels)


def pyramid_texel_size(k: int) -> float:
    """Texel width (level-0 pixels) of Gaussian-pyramid slice k: 1 up to slice 2, else 2^(k-2)."""
    return 1.0 if k < PYRAMID_FULL_SLICES else float(2 ** (k - 2))


def mip_texel_size(k: int) -> float:
    """Texel width (level-0 pixels) of MIP level k: 2^k."""
    return float(2 ** k)


def level_sizes(texel_size, height: int, width: int, levels: int) -> tuple[tuple[int, int], ...]:
    """(h_k, w_k) of each level: the image in texels of `texel_size(k)` level-0 pixels (a
    pre-filter record's `texel_size`), rounded up (the MIP's halving,
    rounded up at each level, is the same: ceil(ceil(n / 2) / 2) = ceil(n / 4)); full size for
    the Gaussian stack, MIP level k - 2's for pyramid slice k >= 3."""
    return tuple((-(-height // int(texel_size(k))), -(-width // int(texel_size(k)))) for k in range(levels))


def level_offsets(sizes) -> tuple[int, ...]:
    """First texel of each level in an atlas that stores the levels of `sizes` one after another."""
    out, o = [], 0
    for hh, ww in sizes:
        out.append(o)
        o += hh * ww
    return tuple(out)


def divmod_opaque(i, n, inv_n):
    """(i // n, i % n) for UInt32 i and an opaque UInt32 n with Float64 inv_n = 1 / n: the
    quotient is floor((i + 1/2) / n), whose fraction lies >= 1/(2n) from an integer, so the
    float64 product cannot round across one (for i < 2^32). No integer division in the kernel."""
    import drjit as dr
    F = jit_types("float64")
    q = F.UInt32(dr.floor((F.Float(i) + 0.5) * inv_n))
    return q, i - q * n


# the opaque scalars of the build being recorded or replayed (`frozen_build`), None elsewhere
_CONSTANTS: Callable | None = None


def opaque(tp, value):
    """`dr.opaque(tp, value)`; inside a `frozen_build`, that build's own evaluated copy, an
    input of its recording (made inside one, each would be a memset at every replay)."""
    if _CONSTANTS is not None:
        return _CONSTANTS(tp, value)
    import drjit as dr
    return dr.opaque(tp, value)


def opaque_size(n: int):
    """An opaque size and its float64 inverse (sizes stay out of the kernels' source)."""
    F = jit_types("float64")
    return opaque(F.UInt32, n), opaque(F.Float, 1.0 / n)


def _with_constants(provide: Callable, fn: Callable, *args):
    global _CONSTANTS
    outer, _CONSTANTS = _CONSTANTS, provide
    try:
        return fn(*args)
    finally:
        _CONSTANTS = outer


def frozen_build(cache: dict, key: tuple, build: Callable) -> Callable:
    """`build(*args)` (Dr.Jit pytrees in and out) traced once per `key` and replayed after:
    the first call runs it as it is and lists the opaque scalars it asks for (`opaque`); the
    second records it as a `dr.freeze`d function that takes them, made once, as inputs; later
    calls replay that recording (its kernels, no Python and no memsets). Keyed here, not by
    freeze, whose key does not see the Python ints and strings `build` closes over. `cache`
    holds the entry per key (the caller's, so tests can count and clear them)."""
    import drjit as dr
    entry = cache.get(key)
    if entry is None:
        asked: list = []

        def listing(tp, value):
            asked.append((tp, value))
            return dr.opaque(tp, value)

        def first(*args):
            out = _with_constants(listing, build, *args)
            consts = [dr.opaque(tp, value) for tp, value in asked]

            def recorded(consts_, *args_):
                it = iter(range(len(asked)))

                def replay(tp, value):
                    i = next(it)
                    if asked[i] != (tp, value):
                        raise RuntimeError(f"frozen build {key}: constant {i} changed from {asked[i]} to "
                                           f"{(tp, value)}")
                    return consts_[i]
                return _with_constants(replay, build, *args_)
            cache[key] = (dr.freeze(recorded, warn_after=1000), consts)
            return out
        return first
    f, consts = entry
    return lambda *args: f(consts, *args)


def scatter_planes(atlas, arrs: list, T, offset: int = 0):
    """Write C <= 3 planes (flat, one value per texel) into the T.Float `atlas` from texel
    `offset` on, components interleaved: one C-vector scatter, one kernel."""
    import drjit as dr
    V = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[len(arrs)]
    lane = dr.arange(T.UInt32, dr.width(arrs[0])) + opaque(T.UInt32, offset)
    dr.scatter(atlas, V(*[T.Float(a) for a in arrs]), lane)


def run_steps(steps):
    """Run a build written as steps (a generator that yields the arrays to evaluate where it
    needs them evaluated, and returns its atlas): its result."""
    return run_together([steps])[0]


def run_together(builds: list) -> list:
    """Run several step builds side by side: each round evaluates what every unfinished build
    yielded in one `dr.eval`, so the same pass of several channels (same size) is one kernel."""
    import drjit as dr
    out, pending, todo = [None] * len(builds), {}, dict(enumerate(builds))

    def advance(i, gen):
        try:
            pending[i] = next(gen)
        except StopIteration as e:
            out[i] = e.value
            pending.pop(i, None)
            todo.pop(i)
    for i, gen in list(todo.items()):
        advance(i, gen)
    while todo:
        dr.eval(*[x for xs in pending.values() for x in xs])
        for i, gen in list(todo.items()):
            advance(i, gen)
    return out


def reduce_levels(planes: list, height: int, width: int, levels: int, reduce_2x2: Callable, T):
    """`reduce_levels_steps`, run."""
    return run_steps(reduce_levels_steps(planes, height, width, levels, reduce_2x2, T))


def reduce_levels_steps(planes: list, height: int, width: int, levels: int, reduce_2x2: Callable, T):
    """A pyramid atlas (T.Float, `T` a `jit_types` namespace) from C <= 3 level-0 planes.

    `planes`: C flat arrays of height * width texels (row-major), of the type the reduction
    computes in. Level 0 is the planes; each level k+1 (sizes `level_sizes(mip_texel_size, ...)`) is
    `reduce_2x2(taps, my, mx)`, one lane per texel: taps[c] lists plane c's four children
    at (2i, 2j), (2i + 1, 2j), (2i, 2j + 1), (2i + 1, 2j + 1) of level k (a child outside the
    level reads 0), my / mx (Bool) say whether the block has its second row / column; it
    returns level k+1's C planes, which the next level reduces in turn and which are
    rounded once into the atlas (components interleaved, `level_offsets`).
    """
    import drjit as dr
    F = jit_types("float64")
    C = len(planes)
    sizes = level_sizes(mip_texel_size, height, width, levels)
    offsets = level_offsets(sizes)
    total = offsets[-1] + sizes[-1][0] * sizes[-1][1]
    atlas = dr.empty(T.Float, C * total)
    scatter_planes(atlas, planes, T)
    for k in range(1, levels):
        (hp, wp), (hk, wk) = sizes[k - 1], sizes[k]
        wk_op, inv_wk = opaque_size(wk)
        hp_op, _ = opaque_size(hp)
        wp_op, _ = opaque_size(wp)
        lane = dr.arange(F.UInt32, hk * wk)
        i, j = divmod_opaque(lane, wk_op, inv_wk)
        y0, x0 = 2 * i, 2 * j
        my, mx = y0 + 1 < hp_op, x0 + 1 < wp_op
        children = ((y0, x0, True), (y0 + 1, x0, my), (y0, x0 + 1, mx), (y0 + 1, x0 + 1, my & mx))
        taps = [[dr.gather(type(p), p, yy * wp_op + xx, m) for yy, xx, m in children] for p in planes]
        planes = list(reduce_2x2(taps, my, mx))
        scatter_planes(atlas, planes, T, offsets[k])
        yield (*planes, atlas)              # one kernel per level (and per channel, unless run together)
    return atlas
