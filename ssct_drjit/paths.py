"""Camera paths (issue 27): a scene and a camera motion, traced and referenced frame by frame,
scored still (per frame) and in time (`temporal`).

A path moves the scene's first sensor from its authored pose (`motion_cameras`); the step per
frame is in pixels of screen motion, read at the median view depth z of frame 0 (z_m):
- 'pan': the camera turns about its up axis by step px x (2 tan(fov_x / 2) / W) radians a frame;
- 'orbit': the camera circles the point z_m ahead of it, about the world-up through it, by the
  same angle (that point stays centred, nearer and farther ones move);
- 'dolly': the camera moves forward by step px x z_m x 2 / W a frame (a point at z_m on the
  image's side edge moves step px);
- 'drift': the camera moves sideways by step px x z_m x 2 tan(fov_x / 2) / W a frame (a point at
  z_m moves step px; sub-pixel steps barely move the true reflection, so what SSCT changes is its
  instability).
`render_path` renders frame k's GBuffer at camera k, its reference (cached by camera, as every
reference) and SSCT per pre-filter, and scores each frame (relMSE, HDR-FLIP) and each frame
pair (`temporal.temporal_score`) over frame k's glossy pixels and its discontinuity mask
(`discontinuity`, from SSCT's hits with the seed's defaults).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import SSCTError

MOTIONS = ("pan", "orbit", "dolly", "drift")
MAX_PATH_FRAMES = 1024


def _doc(text: str, choices=None) -> dict:
    return {"help": text, "choices": choices}


@dataclass(frozen=True)
class PathParams:
    """A camera path: its motion, frame count and screen motion per frame."""
    motion: str = field(default="orbit", metadata=_doc("camera motion", MOTIONS))
    frames: int = field(default=24, metadata=_doc("frames on the path (the first at the scene's camera)"))
    step_px: float = field(default=1.0, metadata=_doc("screen motion per frame, pixels (at the median depth)"))

    def validate(self) -> "PathParams":
        if self.motion not in MOTIONS:
            raise SSCTError(f"motion: unknown motion '{self.motion}', choose one of {', '.join(MOTIONS)}")
        if isinstance(self.frames, bool) or int(self.frames) != self.frames or not 2 <= int(self.frames) <= MAX_PATH_FRAMES:
            raise SSCTError(f"frames: must be an integer in [2, {MAX_PATH_FRAMES}], got {self.frames!r}")
        if not (math.isfinite(self.step_px) and self.step_px > 0):
            raise SSCTError(f"step_px: must be a finite number > 0, got {self.step_px}")
        return self


def _rotation(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def motion_cameras(camera0, path: PathParams, depth: float) -> list:
    """The path's cameras (`camera.Camera`), frame 0 = `camera0`; `depth`: the median view z."""
    path.validate()
    W = camera0.width
    angle = path.step_px * 2.0 * camera0.tan_half_fov_x / W
    left, up, fwd, origin = (camera0.to_world[:3, i].copy() for i in range(4))
    out = []
    for k in range(int(path.frames)):
        m = camera0.to_world.copy()
        if path.motion == "pan":
            rot = _rotation(up, k * angle)
            m[:3, :3] = rot @ camera0.to_world[:3, :3]
        elif path.motion == "orbit":
            target = origin + depth * fwd
            rot = _rotation(up, k * angle)
            m[:3, :3] = rot @ camera0.to_world[:3, :3]
            m[:3, 3] = target + rot @ (origin - target)
        elif path.motion == "dolly":
            m[:3, 3] = origin + fwd * (k * path.step_px * depth * 2.0 / W)
        else:   # drift
            m[:3, 3] = origin + left * (k * path.step_px * depth * 2.0 * camera0.tan_half_fov_x / W)
        out.append(replace(camera0, to_world=m))
    return out


def set_camera(loaded, camera) -> None:
    """Move the scene's first sensor to `camera`'s pose (`gbuffer.scene_camera` then reads it)."""
    import mitsuba as mi
    params = mi.traverse(loaded.sensor())
    if "to_world" not in params.keys():
        raise SSCTError(f"scene {loaded.name}: its sensor has no to_world to move along a path")
    params["to_world"] = mi.AffineTransform4f(np.asarray(camera.to_world, np.float64))
    params.update()


@dataclass
class PathFrame:
    """One frame of a path: its camera, depth, masks (glossy, discontinuity), reference and each
    filter's reflection."""
    camera: object
    depth: np.ndarray
    masks: dict
    reference: np.ndarray
    variance: np.ndarray
    base: np.ndarray
    reflection: dict            # filter -> HxWx3
    reference_cached: bool


@dataclass
class PathResult:
    """A rendered path: its frames, per-frame still rows and per-pair temporal rows."""
    path: PathParams
    frames: list
    still: list                 # {frame, filter, mask, metric, value}
    temporal: list              # {frame, filter, mask, error, floor, flicker, ref_change, pixels}

    def summary(self) -> dict:
        """filter -> mask -> the still metrics' mean / p95 / max over frames and the temporal
        numbers' means (error against its floor)."""
        from .temporal import path_summary
        out = {}
        for f in dict.fromkeys(r["filter"] for r in self.still):
            out[f] = {}
            for mk in dict.fromkeys(r["mask"] for r in self.still):
                s = {m: path_summary([r["value"] for r in self.still
                                      if r["filter"] == f and r["mask"] == mk and r["metric"] == m])
                     for m in dict.fromkeys(r["metric"] for r in self.still)}
                t = [r for r in self.temporal if r["filter"] == f and r["mask"] == mk]
                with np.errstate(all="ignore"):
                    s["temporal"] = {k: float(np.nanmean([r[k] for r in t])) if t else float("nan")
                                     for k in ("error", "floor", "flicker", "ref_change")}
                out[f][mk] = s
        return out


def render_path(spec, path: PathParams, params, filters=("mip", "gaussian"), cache_dir=None,
                variant: str | None = None, progress=None) -> PathResult:
    """Render, trace and score a path (module doc). `spec`: a `pipeline.FrameSpec` (scene, size,
    GBuffer and reference settings) of frame 0; `params`: TraceParams (its filter replaced by
    each of `filters`); `progress(k)`: called after each frame."""
    from .gbuffer import render_gbuffer, scene_camera
    from .metrics import evaluate
    from .preflight import check_spec
    from .reference import get_reference
    from .scenes import load_scene
    from .temporal import reproject, temporal_score
    from .discontinuity import seed_mask
    from .trace import TraceParams, composite_base, trace
    path.validate()
    check_spec(spec, filters=tuple(filters))
    params = params.validate()
    loaded = load_scene(spec.scene, dict(spec.overrides), spec.roughness, variant)
    W, H = spec.res
    gs = spec.gbuffer

    def gbuffer():
        return render_gbuffer(loaded, W, H, direct_spp=gs.direct_spp, albedo_spp=gs.albedo_spp, seed=gs.seed,
                              layers=gs.layers)
    g0 = gbuffer()
    finite = np.isfinite(g0.depth) & (g0.depth > 0)
    depth = float(np.median(g0.depth[finite])) if finite.any() else 1.0
    cameras = motion_cameras(scene_camera(loaded, W, H), path, depth)
    frames, still, temporal = [], [], []
    for k, cam in enumerate(cameras):
        if k:
            set_camera(loaded, cam)
        g = g0 if k == 0 else gbuffer()
        ref, cached = get_reference(loaded, g, spec.reference, cache_dir=cache_dir)
        base = composite_base(g)
        results = {f: trace(g, replace(params, filter=f)) for f in filters}
        refl = {f: r.reflection.astype(np.float64) for f, r in results.items()}
        glossy = np.asarray(ref.glossy, bool)
        seed = results.get("mip") if replace(params, filter="mip") == TraceParams() else None   # the mask's own trace
        masks = {"glossy": glossy, "discontinuity": seed_mask(g, glossy, seed)}
        fr = PathFrame(g.camera, np.asarray(g.depth, np.float64), masks, ref.radiance, ref.variance, base, refl,
                       cached)
        for f in filters:
            for row in evaluate(refl[f], ref.radiance, masks, ["relmse", "flip-hdr"], variance=ref.variance, base=base):
                still.append({"frame": k, "filter": f, "mask": row.mask, "metric": row.metric, "value": row.value})
        if frames:
            prev = frames[-1]
            rp = reproject(fr.depth, fr.camera, prev.depth, prev.camera)
            for f in filters:
                for mname, mask in masks.items():
                    s = temporal_score(refl[f], prev.reflection[f], fr.reference, prev.reference, fr.variance,
                                       prev.variance, rp, mask)
                    temporal.append({"frame": k, "filter": f, "mask": mname, "error": s.error, "floor": s.floor,
                                     "flicker": s.flicker, "ref_change": s.ref_change, "pixels": s.pixels})
        frames.append(fr)
        if progress:
            progress(k)
    set_camera(loaded, cameras[0])
    return PathResult(path, frames, still, temporal)


def write_animation(result: PathResult, path, exposure: float = 0.0, ms_per_frame: int = 125):
    """An animated WebP (Pillow): per frame, each filter's composite beside the reference's,
    left to right in `frames[0].reflection`'s order, the reference last."""
    from PIL import Image

    from .metrics import tonemap
    images = []
    for fr in result.frames:
        tiles = [fr.base + fr.reflection[f] for f in fr.reflection] + [fr.base + fr.reference]
        row = np.concatenate([tonemap(t, exposure) for t in tiles], axis=1)
        images.append(Image.fromarray((np.clip(row, 0, 1) * 255 + 0.5).astype(np.uint8)))
    images[0].save(path, save_all=True, append_images=images[1:], duration=ms_per_frame, loop=0, lossless=True,
                   format="WEBP")
    return path
