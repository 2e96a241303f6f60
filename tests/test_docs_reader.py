"""An implementer's mirror reflection from docs/exchange.md alone (issue 50): numpy, OpenEXR and
json, nothing of ssct_drjit. On an export of `mirror-wall` at alpha 0 (a perfect mirror floor) it
must reproduce the suite's mirror reflection on the pixels whose reflection is on screen: R1, the
path-traced reference's screen-visible samples, to relMSE below 0.03 (measured 0.012 at 64x48;
SSCT with MIP scores 0.068 there). Reading `depth` as the distance along the ray, not view z,
it fails."""
import json
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

import cli_helpers

ROOT = Path(__file__).resolve().parents[1]
BOUND = 0.03



def read_exr(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def rgb(ch, name):
    return np.stack([ch[f"{name}.{c}"] for c in "RGB"], -1).astype(np.float64)


def mirror_reflection(export: Path, steps: int = 400, refine: int = 24, depth_is_z: bool = True) -> np.ndarray:
    """L_glossy of a mirror floor from the export's files and the docs' formulas: each pixel's view
    position from depth and the intrinsics, the mirror direction about its normal, a march in view
    space with bisection, `direct` at the hit times `glossy_albedo`. `depth_is_z` False reads
    `depth` as the distance along the ray (Mitsuba's depth AOV): the mistake the test shows failing."""
    g = read_exr(export / "gbuffer.exr")
    cam = json.loads((export / "camera.json").read_text())
    k, W, H = cam["intrinsics"], cam["width"], cam["height"]
    depth = g["depth"].astype(np.float64)
    n = np.stack([g[f"normal.{c}"] for c in "XYZ"], -1).astype(np.float64)
    direct, albedo = rgb(g, "direct"), rgb(g, "glossy_albedo")
    ys, xs = np.mgrid[0:H, 0:W]
    d = np.stack([-(xs + 0.5 - k["cx"]) / k["fx"], (k["cy"] - ys - 0.5) / k["fy"], np.ones((H, W))], -1)
    surf = np.isfinite(depth) & (depth > 0)
    v = d / np.linalg.norm(d, axis=-1, keepdims=True)
    p = np.where(surf[..., None], (d if depth_is_z else v) * np.where(surf, depth, 0)[..., None], 0.0)   # view
    r = v - 2 * (v * n).sum(-1, keepdims=True) * n                                        # mirror direction
    scored = surf & ((albedo.max(-1) > 0) | (np.stack([g[f"f0.{c}"] for c in "RGB"], -1).max(-1) > 0))
    P, R = p[scored], r[scored]
    t = np.geomspace(1e-3, 1e3, steps)

    def lookup(q):
        z = q[..., 2]
        u = k["cx"] - k["fx"] * q[..., 0] / np.where(z > 0, z, 1)
        w = k["cy"] - k["fy"] * q[..., 1] / np.where(z > 0, z, 1)
        inside = (z > cam["near_clip"]) & (u >= 0) & (u < W) & (w >= 0) & (w < H)
        iu, iw = np.clip(u.astype(int), 0, W - 1), np.clip(w.astype(int), 0, H - 1)
        return inside, iu, iw, z

    L = np.zeros((len(P), 3))
    lo = np.zeros(len(P))
    hi = np.full(len(P), np.nan)
    prev_t = np.zeros(len(P))
    front = np.zeros(len(P), bool)               # has the ray been in front of the depth buffer yet?
    for ti in t:                                   # first step that passes behind it after that
        q = P + ti * R
        inside, iu, iw, z = lookup(q)
        zb = depth[iw, iu]
        behind = inside & front & (z >= zb) & (z - zb < 0.1 * z) & np.isnan(hi)
        hi = np.where(behind, ti, hi)
        front |= inside & (z < zb * (1 - 1e-3))
        lo = np.where(np.isnan(hi), ti, lo)
        prev_t = lo
    found = ~np.isnan(hi)
    a, b = prev_t.copy(), np.where(found, hi, 0)
    for _ in range(refine):                       # bisection between the last step in front and behind
        m = 0.5 * (a + b)
        inside, iu, iw, z = lookup(P + m[:, None] * R)
        beh = inside & (z >= depth[iw, iu])
        b, a = np.where(beh, m, b), np.where(beh, a, m)
    inside, iu, iw, z = lookup(P + b[:, None] * R)
    ok = found & inside
    L[ok] = direct[iw[ok], iu[ok]]                # the hit's direct light (toward the camera: the docs' approximation)
    out = np.zeros((H, W, 3))
    out[scored] = albedo[scored] * L
    return out


def _relmse(t, r, m):
    return float((((t - r) ** 2 / (r ** 2 + 0.01)).mean(-1))[m].mean())     # the docs' relMSE, eps 0.01


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    d = tmp_path_factory.mktemp("reader")
    r = cli_helpers.run_cli("export", "mirror-wall", "--roughness", "0", "--res", "64x48", "--spp", "4",
                            "--albedo-spp", "8", "--target-rel-error", "0.1", "--spp-max", "256",
                            "-o", str(d), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return d / "mirror-wall-a0-64x48"


def _masks(export):
    ref = read_exr(export / "reference" / "reference.exr")
    r0, r1 = np.stack([ref[c] for c in "RGB"], -1).astype(np.float64), rgb(ref, "screen")
    lum = lambda a: a @ np.array([0.2126, 0.7152, 0.0722])        # noqa: E731 - the docs' weights
    glossy = ref["glossy"] > 0
    onscreen = glossy & (lum(r0) > 1e-6) & (lum(r1) >= 0.9 * lum(r0))
    return r1, onscreen


def test_the_docs_alone_give_the_mirror_reflection(export):
    import inspect
    assert "ssct_drjit" not in inspect.getsource(mirror_reflection)
    r1, onscreen = _masks(export)
    assert onscreen.sum() > 300
    assert _relmse(mirror_reflection(export), r1, onscreen) < BOUND


def test_depth_read_as_ray_distance_fails(export):
    r1, onscreen = _masks(export)
    assert _relmse(mirror_reflection(export, depth_is_z=False), r1, onscreen) > 3 * BOUND
