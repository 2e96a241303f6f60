"""The exchange format (docs/exchange.md): one frame exported for an implementation outside the
suite, and the checks its image passes before it is scored.

An export folder (`export_frame`, `ssct export`) holds
- `gbuffer.exr`: the GBuffer the implementation reads (`gbuffer.save_gbuffer`: view-space depth
  and normals, linear Rec.709 radiance, the glossy lobe's parameters),
- `reference/`: what its image is scored against (`reference.save_reference`: R0 with its
  variance, R1 the screen-visible part, the glossy mask),
- `camera.json`: the camera as matrices with their conventions,
- `manifest.json`: format name and version, the frame, every channel with units and space, the
  camera, and what the test image must hold (`TEST_IMAGE`).

A test image (`read_test_image`) is an OpenEXR file of the frame's size with float channels R, G,
B: the glossy contribution L_glossy (the reference's quantity, `reference.integrator.SSCTGlossyIntegrator`),
finite and non-negative. `plausibility` compares it with the frame (energy where no glossy lobe
exists, its energy against R0's, resemblance to the composite or to the GBuffer's direct light);
`check_test_image` refuses an implausible image in one line unless told to accept it.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import SSCTError

FORMAT = "ssct-exchange"
VERSION = 1
MANIFEST = "manifest.json"
QUANTITY = ("L_glossy(x, w_o) = integral over the glossy (+ delta) lobe of "
            "f_glossy(x, w_i, w_o) L_direct(x', -w_i) |cos theta_i| dw_i: the radiance the glossy lobe "
            "reflects toward the camera, one bounce of direct light (x' the surface hit from x along w_i, "
            "L_direct(x') its direct illumination reflected toward x, without its emission); 0 where no "
            "glossy lobe; no emission, no direct light, no diffuse lobe at x")
COLOUR_SPACE = "linear Rec.709 / sRGB primaries, D65, scene-referred radiance (Mitsuba's RGB mode); no tone mapping"
TEST_IMAGE = {
    "file": "OpenEXR (.exr), scanline, float32 or float16",
    "channels": {"R": "L_glossy, red", "G": "L_glossy, green", "B": "L_glossy, blue"},
    "size": "the GBuffer's width x height",
    "quantity": QUANTITY, "colour_space": COLOUR_SPACE,
    "values": "finite and >= 0 on every pixel; 0 where the GBuffer has no glossy lobe",
}
CHANNELS = {   # gbuffer.exr channel group -> (units, space)
    "depth": ("scene units, view-space z (> 0 in front of the camera), +inf where no surface", "view"),
    "normal.X/Y/Z": ("unit shading normal, 0 where no surface", "view"),
    "emission.R/G/B": ("emitted radiance toward the camera", COLOUR_SPACE),
    "direct.R/G/B": ("direct illumination reflected toward the camera, without emission", COLOUR_SPACE),
    "glossy_albedo.R/G/B": ("directional albedo of the glossy (+ delta) lobe toward the camera, in [0, 1]", "-"),
    "roughness": ("GGX alpha of the glossy lobe, 0 where none", "-"),
    "f0.R/G/B": ("specular reflectance at normal incidence, 0 where no lobe", "-"),
    "albedo.R/G/B": ("directional albedo of the diffuse lobe", "-"),
}
CAMERA_CONVENTIONS = {
    "view_space": "right-handed; the camera looks along +z; +y up; +x to the image's left "
                  "(Mitsuba's perspective sensor: image u grows with -x)",
    "pixel": "pixel (i, j) covers [i, i+1) x [j, j+1), row 0 at the top; its centre (i + 0.5, j + 0.5) "
             "is the GBuffer's camera ray",
    "to_world": "4x4, view -> world, column vectors (p_world = M p_view)",
    "projection": "4x4 clip matrix of view space as above, w_clip = z: x_ndc = -x / (z tan(fov_x/2)) "
                  "grows to the image's right, y_ndc = y / (z tan(fov_y/2)) up, z_ndc from -1 at near_clip "
                  "to +1 at far_clip",
}
# plausibility: an image is refused when any of these holds (codes as `plausibility` names them)
OUTSIDE_SHARE = 0.01         # of its luminance on pixels without a glossy lobe
ENERGY_RANGE = (0.1, 10.0)   # its luminance sum over the glossy pixels: >= 0.1 x R1's, <= 10 x R0's
SCREEN_VISIBLE = 0.01        # R1 carries energy: more than this share of R0's (else black is plausible)
_FRAME_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class StandardSet:
    """A versioned, named list of frames (scene, GGX alpha) at one resolution with the sweeps'
    GBuffer and reference settings, every content class among them: `ssct export --standard`
    writes it, so an engine team scores its method on the frames the suite publishes."""
    name: str
    version: int
    res: tuple[int, int]
    frames: tuple[tuple[str, float], ...]

    def specs(self) -> list:
        from dataclasses import replace
        from ..gbuffer.settings import GBufferSettings
        from ..pipeline import FrameSpec
        from ..reference import ReferenceParams
        g = GBufferSettings(direct_spp=64, albedo_spp=64)
        ref = ReferenceParams(target_rel_error=0.03, spp_max=16384)
        return [replace(FrameSpec(scene=sc, roughness=a, res=self.res), gbuffer=g, reference=ref)
                for sc, a in self.frames]


# two or three frames of each content class (scenes.content.CONTENT_CLASSES); a new list is a new version
STANDARD = StandardSet("ssct-standard", 1, (256, 192), (
    ("spheres", 0.1), ("corridor", 0.05), ("veach-plates", 0.2),          # flat
    ("gallery", 0.1), ("market", 0.2),                                    # textured
    ("puddles", 0.1), ("ripples", 0.2),                                   # normal-mapped
    ("railing", 0.1), ("fence", 0.2),                                     # thin
    ("window", 0.1), ("spotlights", 0.2),                                 # hdr
    ("outdoor", 0.1), ("street", 0.2)))                                   # outdoor


def standard_index(specs) -> dict:
    """standard.json: the set's name, version, resolution and its frames with their classes."""
    from ..scenes import content_class
    return {"name": STANDARD.name, "version": STANDARD.version, "res": list(STANDARD.res),
            "frames": [{"frame": frame_id(s), "scene": s.scene, "roughness": s.roughness,
                        "content": content_class(s.scene)} for s in specs]}


def frame_id(spec) -> str:
    """'<scene>-a<alpha>-<W>x<H>' ('<scene>-own-<W>x<H>' at the scene's own roughness; with
    --set overrides, the first 8 hex digits of the frame's key after it)."""
    name = Path(spec.scene).stem if str(spec.scene).endswith(".xml") else spec.scene
    a = "own" if spec.roughness is None else f"a{spec.roughness:g}"
    fid = f"{name}-{a}-{spec.res[0]}x{spec.res[1]}"
    return fid if not spec.overrides else f"{fid}-{spec.key[:8]}"


def projection_matrix(camera) -> list[list[float]]:
    """The OpenGL-style clip matrix of the suite's view space (see CAMERA_CONVENTIONS)."""
    n, f = float(camera.near_clip), float(camera.far_clip)
    tx, ty = camera.tan_half_fov_x, camera.tan_half_fov_y
    return [[-1.0 / tx, 0.0, 0.0, 0.0], [0.0, 1.0 / ty, 0.0, 0.0],
            [0.0, 0.0, (f + n) / (f - n), -2.0 * f * n / (f - n)], [0.0, 0.0, 1.0, 0.0]]


def camera_record(camera) -> dict:
    import math
    fx = camera.width / (2.0 * camera.tan_half_fov_x)        # pixels; the principal point is the centre
    fy = camera.height / (2.0 * camera.tan_half_fov_y)
    return {"width": camera.width, "height": camera.height, "fov_x_deg": camera.fov_x,
            "fov_y_deg": math.degrees(2.0 * math.atan(camera.tan_half_fov_y)),
            "intrinsics": {"fx": fx, "fy": fy, "cx": camera.width / 2.0, "cy": camera.height / 2.0,
                           "units": "pixels; pixel (x, y)'s centre is (x + 0.5, y + 0.5)"},
            "near_clip": camera.near_clip, "far_clip": camera.far_clip,
            "to_world": camera.to_world.tolist(), "world_to_view": camera.world_to_view.tolist(),
            "projection": projection_matrix(camera), "conventions": CAMERA_CONVENTIONS}


def export_frame(spec, out_dir, cache_dir=None, progress=None) -> Path:
    """Render (or take from the cache) one frame and write its export folder; returns it."""
    from ..base.version import __version__
    from ..reference import status as reference_status
    from ..base.files import write_text_atomic
    from ..gbuffer import save_gbuffer
    from ..pipeline import prepare_frame
    from ..reference import save_reference
    f = prepare_frame(spec, cache_dir=cache_dir, progress=progress, with_probe=False)
    st = reference_status.status(f.reference.info)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_gbuffer(f.gbuffer, out / "gbuffer.exr")
    save_reference(f.reference, out / "reference")
    cam = camera_record(f.gbuffer.camera)
    write_text_atomic(out / "camera.json", json.dumps(cam, indent=1))
    manifest = {
        "format": FORMAT, "version": VERSION, "suite": __version__, "frame": frame_id(spec),
        "scene": {"name": f.scene_name, "source": str(spec.scene) if str(spec.scene).endswith(".xml") else spec.scene,
                  "roughness": spec.roughness, "overrides": dict(spec.overrides), "content_hash": f.content_hash,
                  "frame_key": spec.key},
        "res": list(spec.res), "files": {"gbuffer": "gbuffer.exr", "reference": "reference/reference.exr",
                                         "camera": "camera.json"},
        "gbuffer_channels": {k: {"units": u, "space": s} for k, (u, s) in CHANNELS.items()},
        "reference": {"quantity": QUANTITY, "noise_level": f.reference.info.get("noise_level"),
                      **{k: st[k] for k in ("target", "spp", "spp_cap", "converged")},
                      **({"warning": reference_status.warning(st)} if reference_status.warning(st) else {}),
                      "channels": {"R/G/B": "R0: L_glossy, path traced", "variance.R/G/B": "variance of R0's mean",
                                   "screen.R/G/B": "R1: the samples whose secondary hit the GBuffer shows",
                                   "glossy": "1 where the pixel has a glossy lobe (the scored pixels)"}},
        "camera": cam, "test_image": TEST_IMAGE,
    }
    write_text_atomic(out / MANIFEST, json.dumps(manifest, indent=1, default=str))
    return out


@dataclass
class Export:
    """An export folder read back: what scoring an image needs."""
    path: Path
    manifest: dict
    gbuffer: object            # gbuffer.GBuffer
    reference: object          # reference.Reference
    base: np.ndarray           # HxWx3 emission + direct (the composite without reflections)

    @property
    def frame(self) -> str:
        return self.manifest["frame"]


def load_export(path, manifest_required: bool = True) -> Export:
    """An export folder (manifest.json, gbuffer.exr, reference/); errors name the file. Without
    `manifest_required`, a folder of `ssct run` (gbuffer.exr, reference/) reads too, its name as
    the frame."""
    from ..gbuffer import load_gbuffer
    from ..reference import load_reference
    from ..trace import composite_base
    path = Path(path)
    m = path / MANIFEST
    for need in ("gbuffer.exr", "reference/reference.exr"):
        if not (path / need).is_file():
            raise SSCTError(f"{path}: {need} is missing (a folder written by `ssct export` or `ssct run`)")
    if not m.is_file() and not manifest_required:
        g, ref = load_gbuffer(path / "gbuffer.exr"), load_reference(path / "reference")
        return Export(path, {"format": FORMAT, "version": VERSION, "frame": path.resolve().name}, g, ref,
                      composite_base(g))
    if not m.is_file():
        raise SSCTError(f"{path}: no {MANIFEST} (an export folder is written by `ssct export`)")
    try:
        manifest = json.loads(m.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise SSCTError(f"{m}: not JSON ({' '.join(str(e).split())})") from None
    if not isinstance(manifest, dict):
        raise SSCTError(f"{m}: must be a JSON object, got {type(manifest).__name__} {str(manifest)[:40]}")
    if manifest.get("format") != FORMAT or isinstance(manifest.get("version"), bool) \
            or not isinstance(manifest.get("version"), int):
        raise SSCTError(f"{m}: not an {FORMAT} manifest (format {manifest.get('format')!r})")
    if manifest["version"] > VERSION:
        raise SSCTError(f"{m}: format version {manifest['version']}, this suite reads up to {VERSION}")
    if not _FRAME_ID.match(str(manifest.get("frame", ""))):
        raise SSCTError(f"{m}: key 'frame' is missing or not a file name: {manifest.get('frame')!r}")
    g = load_gbuffer(path / "gbuffer.exr")
    ref = load_reference(path / "reference")
    if ref.radiance.shape[:2] != (g.height, g.width):
        raise SSCTError(f"{path / 'reference'}: {ref.radiance.shape[1]}x{ref.radiance.shape[0]}, "
                        f"the GBuffer is {g.width}x{g.height}")
    res = manifest.get("res")
    if res is not None and (not isinstance(res, list) or [int(x) if isinstance(x, int) and not isinstance(x, bool)
                                                          else None for x in res] != [g.width, g.height]):
        raise SSCTError(f"{m}: key 'res' is {res!r}, its gbuffer.exr is [{g.width}, {g.height}]")
    return Export(path, manifest, g, ref, composite_base(g))


def find_exports(path) -> list[Export]:
    """An export folder, or a folder of them (each sub-folder with a manifest), by frame id."""
    path = Path(path)
    if (path / MANIFEST).is_file():
        return [load_export(path)]
    if not path.is_dir():
        raise SSCTError(f"{path}: no such folder (an export folder, or a folder of them, from `ssct export`)")
    subs = sorted(p for p in path.iterdir() if (p / MANIFEST).is_file())
    if not subs:
        raise SSCTError(f"{path}: holds no export folder (no */{MANIFEST})")
    out = [load_export(p) for p in subs]
    seen = {}
    for e in out:
        if e.frame in seen:
            raise SSCTError(f"{e.path}: frame '{e.frame}' is exported twice (also {seen[e.frame]})")
        seen[e.frame] = e.path
    return out


def read_test_image(path, export: Export) -> np.ndarray:
    """A test image as HxWx3 float64: an OpenEXR file with R, G, B of the export's size, finite
    and non-negative; one-line errors naming the file and the channel."""
    from ..base.exr import read_exr
    path = Path(path)
    if not path.is_file():
        raise SSCTError(f"{path}: no such file")
    ch, _ = read_exr(path, size=(export.gbuffer.width, export.gbuffer.height))
    for c in "RGB":
        if c not in ch:
            raise SSCTError(f"{path}: channel '{c}' is missing (it has {', '.join(sorted(ch)) or 'none'}; "
                            "the test image holds L_glossy in R, G, B)")
        if ch[c].dtype.kind != "f":
            raise SSCTError(f"{path}: channel '{c}' is {ch[c].dtype}, expected float32 or float16")
    test = np.stack([ch[c] for c in "RGB"], -1).astype(np.float64)
    W, H = export.gbuffer.width, export.gbuffer.height
    if test.shape[:2] != (H, W):
        raise SSCTError(f"{path}: {test.shape[1]}x{test.shape[0]}, frame {export.frame} is {W}x{H}")
    for i, c in enumerate("RGB"):
        bad = int((~np.isfinite(test[..., i])).sum())
        if bad:
            raise SSCTError(f"{path}: channel '{c}' has {bad} NaN/Inf pixel(s)")
        neg = int((test[..., i] < 0).sum())
        if neg:
            raise SSCTError(f"{path}: channel '{c}' has {neg} negative pixel(s) (radiance is >= 0)")
    return test


def _lum(a):
    from ..measure.budget import luminance
    return luminance(np.asarray(a, np.float64))


def plausibility(test: np.ndarray, export: Export) -> list[tuple[str, str]]:
    """(code, one-line reason) for every way `test` does not look like the frame's glossy
    contribution: 'black', 'composite', 'direct', 'outside', 'energy'. Empty: plausible. A
    screen-space method sees at most R1 (the screen-visible reference): black, or far below R1,
    is implausible only where R1 carries energy (a frame whose reflections are all off screen
    may well be black)."""
    ref = export.reference
    glossy = np.asarray(ref.glossy, bool)
    lt, l0, l1 = _lum(test), _lum(ref.radiance), _lum(ref.rung1())
    total, on_glossy = float(lt.sum()), float(lt[glossy].sum())
    r0, r1 = float(l0[glossy].sum()), float(l1[glossy].sum())
    visible = r1 > SCREEN_VISIBLE * r0
    if total == 0.0:
        return [("black", "the image is black on every pixel, where the screen-visible reference R1 carries "
                          f"{r1 / r0:.0%} of R0's energy: nothing was written?")] if visible else []
    out = []

    def rel(a, b):
        return float(np.sum((a - b) ** 2) / max(np.sum(b ** 2), 1e-30))
    d_ref = rel(test, ref.radiance)
    d_comp, d_direct = rel(test, export.base + ref.radiance), rel(test, export.base)
    if min(d_comp, d_direct) < min(d_ref, 0.5):
        # emission + direct under it: with a reflection on top (what is left resembles R0) it is the
        # composite, with none (what is left is as far from R0 as black is) it is the direct light
        d_rest = rel(test - export.base, ref.radiance)
        if d_rest < 0.9:           # zero (no reflection) is at 1
            out.append(("composite", f"it resembles the composite (emission + direct + reflection: relative "
                                     f"distance {min(d_comp, d_direct):.3g}) more than the glossy reference R0 "
                                     f"({d_ref:.3g})"))
        else:
            out.append(("direct", f"it resembles the GBuffer's emission + direct light (relative distance "
                                  f"{d_direct:.3g}) more than the glossy reference R0 ({d_ref:.3g}), and holds "
                                  "no reflection on top of it"))
    outside = 1.0 - on_glossy / total
    if outside > OUTSIDE_SHARE:
        out.append(("outside", f"{outside:.1%} of its luminance lies on the {int((~glossy).sum())} pixels "
                               "without a glossy lobe (the quantity is 0 there)"))
    if r0 > 0 and on_glossy > ENERGY_RANGE[1] * r0:
        out.append(("energy", f"its luminance on the glossy pixels is {on_glossy / r0:.3g}x R0's (plausible: "
                              f"at most {ENERGY_RANGE[1]:g}x)"))
    elif visible and on_glossy < ENERGY_RANGE[0] * r1:
        out.append(("energy", f"its luminance on the glossy pixels is {on_glossy / r1:.3g}x the screen-visible "
                              f"reference R1's (plausible: at least {ENERGY_RANGE[0]:g}x)"))
    return out


def check_test_image(path, export: Export, accept_implausible: bool = False, warn=None) -> np.ndarray:
    """`read_test_image`, then `plausibility`: an implausible image is refused with its first
    reason (SSCTError), or with `accept_implausible` scored after `warn(line)` for each reason."""
    test = read_test_image(path, export)
    problems = plausibility(test, export)
    if problems and not accept_implausible:
        code, why = problems[0]
        raise SSCTError(f"{path}: refused ({code}): {why}; the test image holds L_glossy only "
                        "(docs/exchange.md; --accept-implausible scores it anyway)")
    for code, why in problems:
        if warn:
            warn(f"{path}: implausible ({code}), scored as asked: {why}")
    return test


def score(test: np.ndarray, export: Export, metrics, masks) -> list:
    """metrics.MetricRow per (metric, mask) of `test` against the export's R0 (the perceptual
    metrics on the composite), masks from `pipeline.frame_masks`."""
    from ..measure.metrics import evaluate
    from ..pipeline import frame_masks
    all_masks = frame_masks(export.reference)
    for m in masks:
        if m not in all_masks:
            raise SSCTError(f"mask '{m}': choose from {', '.join(all_masks)}")
    return evaluate(test, export.reference.radiance, {m: all_masks[m] for m in masks}, list(metrics),
                    variance=export.reference.variance, base=export.base)
