"""A camera path's parameters and motions, its spec (the sweeps' unit protocol) and its
prepared frames: GBuffer, reference(s) and masks per camera."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..base.errors import SSCTError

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

        from ..base.keys import digest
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
            from ..measure.metrics import flip_map
            from ..measure.temporal import temporal_score, warp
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

    from ..gbuffer import scene_camera
    from ..pipeline import frame_on_scene
    from ..preflight import check_spec
    from ..reference import get_reference
    from ..scenes import load_scene
    from ..measure.temporal import reproject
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
