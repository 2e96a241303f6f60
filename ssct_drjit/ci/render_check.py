"""The renderer on its own (tests/test_renderer.py): a committed input (`case_inputs`) rendered
again and compared with robust statistics whose limits are statements about the quantities
(float32 rounding of a ray's hit and of its shading), not about the machine that wrote the files,
and the planted defects they must catch (`turned`, a wrong roughness, swapped AOVs)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

DEPTH_REL = 1e-4          # a pixel's view z "moved" beyond this relative change
NORMAL_DEG = 0.5          # a normal "turned" beyond this angle (degrees)
COLOUR_REL = 1e-2         # a colour channel's pixel "changed" beyond this relative change
COLOUR_ATOL = 1e-4        # ... and this absolute one (radiance, albedo units)
GBUFFER_LIMITS = {        # share of the frame's pixels (coverage) or of the pixels both cover (others)
    "coverage": 0.005,    # silhouettes only: a near-tangent camera ray may miss or hit
    "depth": 0.01, "normal": 0.01,
    "colour": 0.02,       # per channel: a shadow or BSDF sample whose ray moved by an ulp may flip
    "energy": 2e-3,       # per channel: |sum new - sum old| / sum old over the pixels both cover
}
REFERENCE_Z_FLOOR = 4.0   # the |z| bound of a tile's or the image's radiance sum is never below this


def gbuffer_change(new, old) -> dict:
    """Robust statistics of a GBuffer `new` against `old`: the share of pixels whose coverage
    flips (of all pixels), whose depth moves by more than DEPTH_REL relative, whose normal turns
    by more than NORMAL_DEG, and per colour channel the share beyond COLOUR_REL (and COLOUR_ATOL)
    and the relative change of its sum (of the pixels both cover)."""
    cov_n, cov_o = new.surface_mask, old.surface_mask
    both = cov_n & cov_o
    nb = max(int(both.sum()), 1)
    out = {"coverage": float((cov_n != cov_o).mean())}
    zn, zo = new.depth[both].astype(np.float64), old.depth[both].astype(np.float64)
    out["depth"] = float((np.abs(zn - zo) > DEPTH_REL * zo).sum() / nb)
    cos = np.clip(np.sum(new.normal[both].astype(np.float64) * old.normal[both], -1), -1, 1)
    out["normal"] = float((np.degrees(np.arccos(cos)) > NORMAL_DEG).sum() / nb)
    for name in ("emission", "direct", "glossy_albedo", "roughness", "f0", "albedo"):
        a, b = getattr(new, name)[both].astype(np.float64), getattr(old, name)[both].astype(np.float64)
        d = np.abs(a - b)
        changed = (d > COLOUR_REL * np.maximum(np.abs(a), np.abs(b))) & (d > COLOUR_ATOL)
        out[f"colour.{name}"] = float((changed.reshape(len(a), -1).any(-1)).sum() / nb)
        sb = float(np.abs(b).sum())
        out[f"energy.{name}"] = float(abs(a.sum() - b.sum()) / sb) if sb > 0 else float(a.sum() != 0)
    return out


def gbuffer_verdict(change: dict) -> list[str]:
    """'statistic value > limit' for every statistic of `gbuffer_change` beyond GBUFFER_LIMITS."""
    return [f"{k} {v:.4g} > {GBUFFER_LIMITS[k.split('.')[0]]:g}" for k, v in change.items()
            if v > GBUFFER_LIMITS[k.split(".")[0]]]


def reference_z(new, old, tile: int = 8) -> dict:
    """Z statistics of two independent references of the same frame (other seeds): the image's
    glossy radiance sum and each tile x tile block's, per channel, against the sum of both
    variances (of the means; a sum over many pixels is close to normal whatever each pixel's
    batch count). {'image': max |z|, 'tiles': max |z|, 'n_tiles': tested blocks}."""
    m = old.glossy & new.glossy
    H, W = m.shape
    zs_tiles = []
    for y in range(0, H, tile):
        for x in range(0, W, tile):
            mm = m[y:y + tile, x:x + tile]
            if mm.sum() < 4:
                continue
            a, b = new.radiance[y:y + tile, x:x + tile][mm], old.radiance[y:y + tile, x:x + tile][mm]
            v = new.variance[y:y + tile, x:x + tile][mm] + old.variance[y:y + tile, x:x + tile][mm]
            var = v.sum(0)
            ok = var > 0
            zs_tiles += list(np.abs((a.sum(0) - b.sum(0))[ok]) / np.sqrt(var[ok]))
    a, b = new.radiance[m], old.radiance[m]
    var = (new.variance[m] + old.variance[m]).sum(0)
    ok = var > 0
    z_img = np.abs(a.sum(0) - b.sum(0))[ok] / np.sqrt(var[ok])
    return {"image": float(z_img.max()) if ok.any() else 0.0,
            "tiles": float(max(zs_tiles)) if zs_tiles else 0.0, "n_tiles": len(zs_tiles)}


def reference_limit(n_tests: int, alpha: float = 1e-3) -> float:
    """The |z| a normal statistic exceeds with family-wise probability `alpha` over `n_tests`
    (Sidak), at least REFERENCE_Z_FLOOR."""
    from scipy import stats
    per = 1 - (1 - alpha) ** (1 / max(n_tests, 1))
    return float(max(REFERENCE_Z_FLOOR, stats.norm.isf(per / 2)))


def rerender_gbuffer(case, like, roughness: float | None = None):
    """A case's GBuffer rendered again with Mitsuba as `like` (a committed GBuffer: its size and
    layers) was, optionally at another roughness (a planted defect)."""
    from ..gbuffer import render_gbuffer, with_layer1
    from ..pipeline import CI_GBUFFER
    from ..scenes import load_scene
    loaded = load_scene(case.scene, {}, case.roughness if roughness is None else roughness)
    g = render_gbuffer(loaded, like.width, like.height, direct_spp=CI_GBUFFER.direct_spp,
                       albedo_spp=CI_GBUFFER.albedo_spp, seed=CI_GBUFFER.seed)
    return with_layer1(loaded, g) if like.layer1 is not None else g


def rerender_reference(case, like, seed: int, roughness: float | None = None):
    """A case's reference (CI_REFERENCE at `seed`) rendered again at `like`'s size."""
    from ..gbuffer import render_gbuffer
    from ..pipeline import CI_GBUFFER, CI_REFERENCE
    from ..reference import render_reference
    from ..scenes import load_scene
    loaded = load_scene(case.scene, {}, case.roughness if roughness is None else roughness)
    g = render_gbuffer(loaded, like.width, like.height, direct_spp=1, albedo_spp=CI_GBUFFER.albedo_spp)
    return render_reference(loaded, g, replace(CI_REFERENCE, seed=int(seed)))


def turned(camera, pixels: float = 1.0):
    """`camera` turned about its up axis by `pixels` pixels' angle at the image centre."""
    import math
    a = math.atan(2 * camera.tan_half_fov_x / camera.width * pixels)
    c, s = math.cos(a), math.sin(a)
    R = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]], np.float64)
    return replace(camera, to_world=camera.to_world @ R)


def layer1_change(new, old) -> dict:
    """The second layer's coverage flips (of all pixels) and depth moves (of those both have)."""
    fn, fo = np.isfinite(new.layer1.depth), np.isfinite(old.layer1.depth)
    both = fn & fo
    zn, zo = new.layer1.depth[both].astype(np.float64), old.layer1.depth[both].astype(np.float64)
    return {"coverage": float((fn != fo).mean()),
            "depth": float((np.abs(zn - zo) > DEPTH_REL * zo).sum() / max(int(both.sum()), 1))}
