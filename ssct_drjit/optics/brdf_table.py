"""Directional albedo of the GGX glossy lobe from a table, for GBuffers without `glossy_albedo`.

The table is precomputed with Mitsuba's own `roughconductor` BSDF (GGX, `material: none`,
visible-normal sampling) over GGX alpha and the view cosine mu = dot(N, -V):

    albedo(alpha, mu, F0) = F0 * A(alpha, mu) + B(alpha, mu)

A 'none' conductor scales a perfect reflector by `specular_reflectance`, so its albedo is
affine in F0: B(alpha, mu) = albedo with specular_reflectance 0 and
A(alpha, mu) = albedo with specular_reflectance 1 minus B (for this BSDF B is 0; it is
computed, not assumed). Each entry is the mean `bsdf.sample` weight over a fixed
64 x 64 stratified grid of sample points (deterministic; the same estimator as the
GBuffer's sampled `glossy_albedo`, without its noise).

Grid: 16 alphas at alpha_i = (i / 15)^2 (denser at low roughness; alpha 0 is Mitsuba's
smooth limit) and 16 cosines mu_j = j / 15 (mu_0 evaluated at 1e-3). Lookup is trilinear:
bilinear in (sqrt(alpha), mu), and exact (affine) in F0. Domain: alpha clamped to [0, 1],
mu to [0, 1]; range: albedo in [0, F0].

The table is committed (`brdf_table_data.py`, written by `python -m ssct_drjit.optics.brdf_table`):
tabulated on each CPU it moved with the CPU, since Mitsuba's BSDF normalises with Dr.Jit's
approximate `rsqrt`, whose last bits differ between instruction sets (AVX-512's `vrsqrt14ps`
against AVX's `vrsqrtps`), and SSSR's sample weights divide by it. `tabulate()` builds it
again with Mitsuba (about 0.1 s with Dr.Jit's kernel cache warm; needs a variant), and
tests/test_brdf_table.py checks that the committed table is what it gives.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

N_ALPHA = 16            # alpha nodes, (i / (N_ALPHA - 1))^2
N_MU = 16               # view-cosine nodes, j / (N_MU - 1)
N_STRATA = 64           # per entry: N_STRATA^2 stratified sample points
MIN_MU = 1e-3           # mu of the first node (mu = 0 is a direction in the tangent plane)


def alpha_nodes() -> np.ndarray:
    return (np.arange(N_ALPHA) / (N_ALPHA - 1)) ** 2


def mu_nodes() -> np.ndarray:
    return np.arange(N_MU) / (N_MU - 1)


def _tabulate(specular_reflectance: float, strata: int = N_STRATA) -> np.ndarray:
    """N_ALPHA x N_MU mean bsdf.sample weight of a GGX 'none' roughconductor."""
    import drjit as dr
    from ..base.variant import use_variant
    mi = use_variant()
    mus = np.maximum(mu_nodes(), MIN_MU)
    n_per = strata * strata
    n = N_MU * n_per
    k = dr.arange(mi.UInt32, n) % n_per
    sample2 = mi.Point2f((mi.Float(k % strata) + 0.5) / strata, (mi.Float(k // strata) + 0.5) / strata)
    mu = mi.Float(np.repeat(mus, n_per).astype(np.float32))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.n = mi.Normal3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    si.wi = mi.Vector3f(dr.sqrt(dr.maximum(1 - mu * mu, 0)), 0, mu)
    from .lobes import glossy_context
    out = np.zeros((N_ALPHA, N_MU))
    for i, alpha in enumerate(alpha_nodes()):
        bsdf = mi.load_dict({"type": "roughconductor", "distribution": "ggx", "material": "none",
                             "alpha": float(alpha),
                             "specular_reflectance": {"type": "rgb", "value": [specular_reflectance] * 3}})
        bs, w = bsdf.sample(glossy_context(), si, 0.5, sample2)
        w = dr.select(bs.pdf > 0, w[0], 0.0)
        out[i] = np.array(w, dtype=np.float64).reshape(N_MU, n_per).mean(axis=1)
    return out


def tabulate() -> tuple[np.ndarray, np.ndarray]:
    """(A, B) built now with Mitsuba's BSDF on this CPU (what `brdf_table_data` holds)."""
    b = _tabulate(0.0)
    a = _tabulate(1.0) - b
    return a, b


@functools.lru_cache(maxsize=None)
def table() -> tuple[np.ndarray, np.ndarray]:
    """(A, B), each N_ALPHA x N_MU float64: albedo = F0 * A + B (see the module doc), the
    committed table: the same on every CPU."""
    from .brdf_table_data import A, B
    a, b = np.array(A, np.float64), np.array(B, np.float64)
    for t in (a, b):
        t.setflags(write=False)
    return a, b


DATA_FILE = Path(__file__).resolve().parent / "brdf_table_data.py"


def write_data(path=DATA_FILE) -> Path:
    """Tabulate (`tabulate`) and write the committed table as a Python module (floats as
    repr: exact)."""
    from ..base import llvm_target
    from ..base.files import write_text_atomic
    a, b = tabulate()
    rows = lambda t: "".join(f"    ({', '.join(repr(float(x)) for x in r)},),\n" for r in t)  # noqa: E731
    text = (f'"""brdf_table\'s A and B ({N_ALPHA} alphas x {N_MU} cosines), written by '
            f'`python -m ssct_drjit.optics.brdf_table`\nunder LLVM target {llvm_target.describe()}."""\n'
            f"A = (\n{rows(a)})\nB = (\n{rows(b)})\n")
    return write_text_atomic(Path(path), text)


def _bilinear(tab: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear lookup of tab (rows x cols) at continuous node coordinates (x: row, y: col)."""
    rows, cols = tab.shape
    x0 = np.clip(np.floor(x), 0, rows - 2).astype(int)
    y0 = np.clip(np.floor(y), 0, cols - 2).astype(int)
    fx, fy = x - x0, y - y0
    top = tab[x0, y0] * (1 - fy) + tab[x0, y0 + 1] * fy
    bot = tab[x0 + 1, y0] * (1 - fy) + tab[x0 + 1, y0 + 1] * fy
    return top * (1 - fx) + bot * fx


def directional_albedo(alpha, cos_theta, f0) -> np.ndarray:
    """Glossy-lobe directional albedo, float32 (..., 3).

    alpha: (...) GGX alpha (NaN -> 0, clamped to [0, 1]); cos_theta: (...) dot(N, -V)
    (NaN -> 0, clamped to [0, 1]); f0: (..., 3) specular reflectance at normal incidence.
    """
    a, b = table()
    alpha = np.clip(np.nan_to_num(np.asarray(alpha, np.float64), nan=0.0), 0.0, 1.0)
    mu = np.clip(np.nan_to_num(np.asarray(cos_theta, np.float64), nan=0.0), 0.0, 1.0)
    x = np.sqrt(alpha) * (N_ALPHA - 1)
    y = mu * (N_MU - 1)
    A = _bilinear(a, x, y)[..., None]
    B = _bilinear(b, x, y)[..., None]
    f0 = np.asarray(f0, np.float64)
    return (f0 * A + B).astype(np.float32)


if __name__ == "__main__":       # python -m ssct_drjit.optics.brdf_table: rewrite brdf_table_data.py
    print(write_data())
