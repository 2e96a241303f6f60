"""Camera paths: a scene and a camera motion, traced and referenced frame by frame,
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
`prepare_path` makes frame k's `pipeline.Frame` at camera k (GBuffer, reference cached by
camera as every reference, masks), and with floor 'seeds' a second reference per frame with the
next seed; `score_path` traces every frame with one TraceParams (`pipeline.score`) and scores
each frame (the still metrics) and each frame pair (`temporal.temporal_score`, and HDR-FLIP of
the frame SSCT shows against the one it would show had it changed as the reference did) over
the masks. Each frame's two references have seeds of their own (`reference_seeds`; a sample
pattern is keyed by seed and launch order, so with one seed a near-static pair's noise
cancelled until a glossy pixel came or went: issue 38). The temporal noise floor is, with
floor 'seeds', half the temporal error of the second reference's change against the first's
(measured), with floor 'variance' what the references' per-pixel variance puts into an
uncorrelated change (an upper bound: bilinear weights, not their squares).
With floor 'seeds' a method's temporal error is also measured against the second reference's
change: the difference between two methods measured against each reference gives two samples
of what the references' noise puts into that difference (`report.temporal`'s verdict).
`render_path` does both for several filters (`ssct path`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import SSCTError

MOTIONS = ("pan", "orbit", "dolly", "drift")
FLOORS = ("seeds", "variance")
MAX_PATH_FRAMES = 1024


def _doc(text: str, choices=None) -> dict:
    return {"help": text, "choices": choices}


@dataclass(frozen=True)
class PathParams:
    """A camera path: its motion, frame count and screen motion per frame."""
    motion: str = field(default="orbit", metadata=_doc("camera motion", MOTIONS))
    frames: int = field(default=24, metadata=_doc("frames on the path (the first at the scene's camera)"))
    step_px: float = field(default=1.0, metadata=_doc("screen motion per frame, pixels (at the median depth)"))
    floor: str = field(default="seeds", metadata=_doc(
        "temporal noise floor: 'seeds' renders a second reference per frame (measured), 'variance' "
        "reads the references' variance (an upper bound, no second render)", FLOORS))

    def validate(self) -> "PathParams":
        if self.motion not in MOTIONS:
            raise SSCTError(f"motion: unknown motion '{self.motion}', choose one of {', '.join(MOTIONS)}")
        if isinstance(self.frames, bool) or int(self.frames) != self.frames or not 2 <= int(self.frames) <= MAX_PATH_FRAMES:
            raise SSCTError(f"frames: must be an integer in [2, {MAX_PATH_FRAMES}], got {self.frames!r}")
        if isinstance(self.step_px, bool) or not isinstance(self.step_px, (int, float)) \
                or not (math.isfinite(self.step_px) and self.step_px > 0):
            raise SSCTError(f"step_px: must be a finite number > 0, got {self.step_px!r}")
        if self.floor not in FLOORS:
            raise SSCTError(f"floor: unknown floor '{self.floor}', choose one of {', '.join(FLOORS)}")
        return self

    @property
    def references_per_frame(self) -> int:
        """References rendered per frame: two with floor 'seeds' (the measured floor), else one."""
        return 2 if self.floor == "seeds" else 1


def reference_seeds(seed: int, k: int) -> tuple[int, int]:
    """Frame k's first and second reference seeds on a path of base seed `seed` (frame 0 keeps
    `seed`, `seed + 1`): every reference of a path its own, so their noise is independent."""
    return seed + 2 * k, seed + 2 * k + 1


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


@dataclass(frozen=True)
class PathSpec:
    """What a path is made from: frame 0's `pipeline.FrameSpec` and the motion (hashable,
    picklable: a Dask task's input, as a FrameSpec is)."""
    frame: object
    path: PathParams
    is_path = True                  # the unit protocol (pipeline.FrameSpec has the same members)

    @property
    def still(self):
        """Frame 0's FrameSpec."""
        return self.frame

    @property
    def frames(self) -> int:
        return int(self.path.frames)

    @property
    def references_per_frame(self) -> int:
        return self.path.references_per_frame

    @property
    def key(self) -> str:
        from dataclasses import asdict

        from .keys import digest
        return digest([self.frame.key, asdict(self.path)], 16)

    @property
    def label(self) -> str:
        return f"{self.frame.label} {self.path.motion} {self.path.frames}x{self.path.step_px:g}px"

    def frame_spec(self, k: int):
        """Frame k's FrameSpec: frame 0's, told apart by its place on the path, its reference
        with the frame's first seed (`reference_seeds`)."""
        p, ref = self.path, self.frame.reference
        return replace(self.frame, path_frame=(p.motion, int(p.frames), float(p.step_px), int(k)),
                       reference=replace(ref, seed=reference_seeds(ref.seed, k)[0]))


@dataclass
class PreparedPath:
    """A prepared path: a `pipeline.Frame` per camera, the second references (floor 'seeds'),
    and where each frame pair's pixels were in the frame before (`temporal.reproject`)."""
    spec: PathSpec
    frames: list
    is_path = True                  # pipeline.Frame: False
    second: list | None
    reprojections: list          # [None, rp(1 <- 0), rp(2 <- 1), ...]
    gbuffer_s: float = 0.0       # every frame's scene load and GBuffer, seconds
    reference_s: float = 0.0     # every frame's references (both seeds), seconds
    references_cached: int = 0   # of the frames' first references, how many came from the cache
    floors: dict = field(default_factory=dict, repr=False)   # (frame, mask) -> the seeds floor, every config's
    seeds_flip_maps: dict = field(default_factory=dict, repr=False)   # frame -> the seeds floor's HDR-FLIP map

    def seeds_floor(self, k: int, mask_name: str, d_r) -> tuple[float, float]:
        """Frame pair (k - 1, k)'s measured floor over a mask: half the temporal error of the
        second reference's change against the first's, and HDR-FLIP of the second reference's
        frame against its previous frame moved by the first's change (`d_r`); once per path
        (the FLIP map once per frame pair, for every mask)."""
        if (k, mask_name) not in self.floors:
            from .metrics import flip_map
            from .temporal import temporal_score, warp
            fr, prev, rp = self.frames[k], self.frames[k - 1], self.reprojections[k]
            r2, r2p = self.second[k].radiance, self.second[k - 1].radiance
            mask = fr.masks[mask_name]
            zero = np.zeros_like(r2)
            pair = temporal_score(r2, r2p, fr.reference.radiance, prev.reference.radiance, zero, zero, rp, mask)
            m = np.asarray(mask, bool) & rp.valid
            if m.any() and k not in self.seeds_flip_maps:
                self.seeds_flip_maps[k] = flip_map(fr.base + r2, fr.base + np.maximum(warp(r2p, rp) + d_r, 0.0))
            flip = float(self.seeds_flip_maps[k][m].mean()) if m.any() else float("nan")
            self.floors[(k, mask_name)] = (0.5 * pair.error, flip)    # E|dR2 - dR1|^2: both references' noise
        return self.floors[(k, mask_name)]


def prepare_path(spec: PathSpec, cache_dir=None, variant: str | None = None, progress=None,
                 with_probe: bool = False) -> PreparedPath:
    """Load the scene once, then per camera of the path its Frame (`pipeline.frame_on_scene`)
    and, with floor 'seeds', its second reference; `progress(k)` after each frame."""
    import time

    from .gbuffer import scene_camera
    from .pipeline import frame_on_scene
    from .preflight import check_spec
    from .reference import get_reference
    from .scenes import load_scene
    from .temporal import reproject
    spec.path.validate()
    check_spec(spec.frame, path=spec.path)
    t0 = time.perf_counter()
    loaded = load_scene(spec.frame.scene, dict(spec.frame.overrides), spec.frame.roughness, variant)
    scene_s = time.perf_counter() - t0
    W, H = spec.frame.res
    frames, second, reps = [], [] if spec.references_per_frame == 2 else None, []
    cameras = None
    try:
        for k in range(int(spec.path.frames)):
            if k:
                set_camera(loaded, cameras[k])
            fr = frame_on_scene(spec.frame_spec(k), loaded, cache_dir=cache_dir, with_probe=with_probe,
                                scene_s=scene_s if k == 0 else 0.0)
            if cameras is None:
                d = np.asarray(fr.gbuffer.depth, np.float64)
                finite = np.isfinite(d) & (d > 0)
                cameras = motion_cameras(scene_camera(loaded, W, H), spec.path,
                                         float(np.median(d[finite])) if finite.any() else 1.0)
            if second is not None:
                t1 = time.perf_counter()
                second_params = replace(spec.frame.reference, seed=reference_seeds(spec.frame.reference.seed, k)[1])
                ref2, _ = get_reference(loaded, fr.gbuffer, second_params, cache_dir=cache_dir)
                second.append(ref2)
                fr.reference_s += time.perf_counter() - t1
            reps.append(None if not frames else reproject(
                fr.gbuffer.depth, fr.gbuffer.camera, frames[-1].gbuffer.depth, frames[-1].gbuffer.camera))
            frames.append(fr)
            if progress:
                progress(k)
    finally:
        if cameras is not None:
            set_camera(loaded, cameras[0])
    return PreparedPath(spec, frames, second, reps, gbuffer_s=sum(f.gbuffer_s for f in frames),
                        reference_s=sum(f.reference_s for f in frames),
                        references_cached=sum(bool(f.reference_cached) for f in frames))


TEMPORAL_METRICS = ("temporal-relmse", "temporal-flip", "flicker")


@dataclass
class PathScore:
    """One TraceParams on a prepared path: each frame's `pipeline.Score`, the per-frame still
    rows and the per-pair temporal rows, the reflections (HxWx3 per frame) and the per-pair
    temporal-error maps."""
    params: object
    scores: list
    still: list                 # {frame, mask, metric, value, noise_floor}
    temporal: list              # {frame, mask, error, error_second, floor, flip, flip_floor, flicker, ref_change, pixels}
    reflections: list
    error_maps: list            # [None, HxW |dS - dR|^2 / (R^2 + eps) mean over RGB, ...]

    def rows(self) -> list[dict]:
        """The path's tidy rows, one per (metric, mask): a still metric's mean over frames
        (`value`, with `value_p95`, `value_max` and the mean noise floor), and the temporal
        metrics' means over frame pairs (`temporal-relmse` and `temporal-flip` with their
        floors, `flicker` with the reference's own change as `ref_change`; `temporal-relmse` also
        against the second reference's change as `value_second_ref`, NaN without one)."""
        from .metrics import HIGHER_IS_BETTER
        from .temporal import path_summary
        out = []
        keys = list(dict.fromkeys((r["metric"], r["mask"]) for r in self.still))
        for m, mk in keys:
            rs = [r for r in self.still if r["metric"] == m and r["mask"] == mk]
            s = path_summary([r["value"] for r in rs])
            floors = [r["noise_floor"] for r in rs if r["noise_floor"] is not None]
            out.append(_row(m, mk, s["mean"], s, _nanmean(floors) if floors else None,
                            _nanmean([r["pixels"] for r in rs]), m in HIGHER_IS_BETTER))
        for mk in dict.fromkeys(r["mask"] for r in self.temporal):
            rs = [r for r in self.temporal if r["mask"] == mk]
            px = _nanmean([r["pixels"] for r in rs])
            for m, v, f in (("temporal-relmse", "error", "floor"), ("temporal-flip", "flip", "flip_floor"),
                            ("flicker", "flicker", None)):
                s = path_summary([r[v] for r in rs])
                row = _row(m, mk, s["mean"], s, None if f is None else _nanmean([r[f] for r in rs]), px, False)
                if m == "flicker":
                    row["ref_change"] = _nanmean([r["ref_change"] for r in rs])
                if m == "temporal-relmse":     # the same against the second reference (floor 'seeds'; else NaN)
                    row["value_second_ref"] = _nanmean([r.get("error_second") for r in rs])
                out.append(row)
        return out


def _nanmean(values) -> float:
    a = np.asarray([v for v in values if v is not None], np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def _row(metric, mask, value, s, floor, pixels, higher) -> dict:
    below = (floor is not None and np.isfinite(value) and np.isfinite(floor)
             and (value >= floor if higher else value <= floor))
    return {"metric": metric, "mask": mask, "value": float(value), "value_p95": s["p95"], "value_max": s["max"],
            "pixels": float(pixels), "noise_floor": floor, "higher_is_better": higher, "below_noise": bool(below),
            "parameters": {}}


def score_path(prepared: PreparedPath, params, metrics=("relmse", "flip-hdr"), masks=("glossy", "discontinuity"),
               warm: int = 0) -> PathScore:
    """Trace every frame of `prepared` with `params` (`pipeline.score`: first call plus `warm`
    timed calls) and score it per frame and per frame pair (module doc)."""
    from .metrics import RELMSE_EPS, flip_map
    from .pipeline import score
    from .temporal import temporal_score, warp
    scores, still, temporal, refl, maps = [], [], [], [], []
    for k, fr in enumerate(prepared.frames):
        s = score(fr, params, metrics=metrics, masks=masks, warm=warm)
        scores.append(s)
        img = s.result.reflection.astype(np.float64)
        refl.append(img)
        for r in s.rows:
            still.append({"frame": k, "mask": r.mask, "metric": r.metric, "value": r.value,
                          "noise_floor": r.noise_floor, "pixels": r.pixels})
        if k == 0:
            maps.append(None)
            continue
        prev, rp = prepared.frames[k - 1], prepared.reprojections[k]
        R, Rp = fr.reference.radiance, prev.reference.radiance
        moved = warp(refl[k - 1], rp)
        d_s = img - moved
        d_r = R - warp(Rp, rp)
        maps.append(np.where(rp.valid, np.mean((d_s - d_r) ** 2 / (np.asarray(R, np.float64) ** 2 + RELMSE_EPS),
                                               axis=-1), np.nan))
        followed = np.maximum(moved + d_r, 0.0)   # the frame had SSCT changed as the reference
        fmap = None                               # HDR-FLIP map of the pair, once for every mask
        for mk in masks:
            mask = fr.masks.get(mk)
            if mask is None:
                continue
            t = temporal_score(img, refl[k - 1], R, Rp, fr.reference.variance, prev.reference.variance, rp, mask)
            m = np.asarray(mask, bool) & rp.valid
            if m.any() and fmap is None:
                fmap = flip_map(fr.base + img, fr.base + followed)
            flip = float(fmap[m].mean()) if m.any() else float("nan")
            floor, flip_floor, error2 = t.floor, float("nan"), float("nan")
            if prepared.second is not None:
                floor, flip_floor = prepared.seeds_floor(k, mk, d_r)
                s2, s2p = prepared.second[k], prepared.second[k - 1]
                error2 = temporal_score(img, refl[k - 1], s2.radiance, s2p.radiance, s2.variance, s2p.variance,
                                        rp, mask).error
            temporal.append({"frame": k, "mask": mk, "error": t.error, "error_second": error2, "floor": floor,
                             "flip": flip, "flip_floor": flip_floor, "flicker": t.flicker,
                             "ref_change": t.ref_change, "pixels": t.pixels})
    return PathScore(params, scores, still, temporal, refl, maps)


@dataclass
class PathResult:
    """`render_path`'s output: the prepared path and each filter's PathScore."""
    path: PathParams
    prepared: PreparedPath
    scores: dict                # filter -> PathScore

    @property
    def still(self) -> list:
        return [{"filter": f, **{k: r[k] for k in ("frame", "mask", "metric", "value")}}
                for f, s in self.scores.items() for r in s.still]

    @property
    def temporal(self) -> list:
        return [{"filter": f, **r} for f, s in self.scores.items() for r in s.temporal]

    def summary(self) -> dict:
        """filter -> mask -> metric -> {mean, p95, max, noise_floor; flicker: ref_change;
        temporal-relmse: second_ref} (the rows of PathScore)."""
        out = {}
        for f, s in self.scores.items():
            for r in s.rows():
                out.setdefault(f, {}).setdefault(r["mask"], {})[r["metric"]] = {
                    "mean": r["value"], "p95": r["value_p95"], "max": r["value_max"], "noise_floor": r["noise_floor"],
                    **({"ref_change": r["ref_change"]} if "ref_change" in r else {}),
                    **({"second_ref": r["value_second_ref"]} if "value_second_ref" in r else {})}
        return out


def render_path(spec, path: PathParams, params, filters=("mip", "gaussian"), cache_dir=None,
                variant: str | None = None, progress=None, masks=("glossy", "discontinuity")) -> PathResult:
    """Prepare the path of `spec` (frame 0's FrameSpec) and score `params` with each of
    `filters` on it (module doc)."""
    from .preflight import check_spec
    path.validate()
    check_spec(spec, filters=tuple(filters), path=path)
    params = params.validate()
    prepared = prepare_path(PathSpec(spec, path), cache_dir=cache_dir, variant=variant, progress=progress,
                            with_probe=params.fallback == "probe")
    scores = {f: score_path(prepared, replace(params, filter=f), masks=masks) for f in filters}
    return PathResult(path, prepared, scores)


ERROR_MAP_MAX = 0.1     # the temporal-error maps' colour scale: |dS - dR|^2 / (R^2 + eps), 0 .. this


def animation_frames(prepared: PreparedPath, columns: list, exposure: float = 0.0) -> list:
    """Per frame from frame 1 (the first with a frame pair) an RGB uint8 image: one column per
    PathScore of `columns`, its composite above its temporal-error map of the pair ending there
    (viridis, 0 .. ERROR_MAP_MAX; black where disoccluded), then the reference's composite above
    black."""
    from matplotlib import colormaps

    from .metrics import tonemap
    cmap = colormaps["viridis"]
    out = []
    for k, fr in enumerate(prepared.frames):
        if k == 0:
            continue
        tops, bottoms = [], []
        for s in columns:
            tops.append(tonemap(fr.base + s.reflections[k], exposure))
            e = s.error_maps[k]
            rgb = cmap(np.clip(np.nan_to_num(e, nan=0.0) / ERROR_MAP_MAX, 0, 1))[..., :3]
            bottoms.append(np.where(np.isfinite(e)[..., None], rgb, 0.0))
        tops.append(tonemap(fr.base + fr.reference.radiance, exposure))
        bottoms.append(np.zeros_like(tops[-1]))
        img = np.concatenate([np.concatenate(tops, axis=1), np.concatenate(bottoms, axis=1)], axis=0)
        out.append((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
    return out


def webp_bytes(images: list, ms_per_frame: int = 125, quality: int = 80) -> bytes:
    """An animated WebP (Pillow, lossy at `quality`, looping) of RGB uint8 frames."""
    import io

    from PIL import Image
    frames = [Image.fromarray(a) for a in images]
    buf = io.BytesIO()
    frames[0].save(buf, save_all=True, append_images=frames[1:], duration=ms_per_frame, loop=0,
                   quality=quality, method=4, format="WEBP")
    return buf.getvalue()


def series(score: PathScore) -> dict:
    """The per-frame curves of a PathScore: mask -> metric -> [value per frame] (temporal ones
    from frame 1, NaN at frame 0), with the temporal floors."""
    n = len(score.reflections)
    out: dict = {}
    for r in score.still:
        out.setdefault(r["mask"], {}).setdefault(r["metric"], [float("nan")] * n)[r["frame"]] = r["value"]
    for r in score.temporal:
        d = out.setdefault(r["mask"], {})
        for name, key in (("temporal-relmse", "error"), ("temporal-relmse floor", "floor"),
                          ("temporal-flip", "flip"), ("flicker", "flicker")):
            d.setdefault(name, [float("nan")] * n)[r["frame"]] = r[key]
    return out
