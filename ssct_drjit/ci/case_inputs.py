"""Committed inputs of the CI cases: what the tracer reads (GBuffer, its second layer, the
probe) and, for the threshold cases, what it is judged against (the reference of every baseline
seed with its variance), rendered once by `ssct thresholds update` and stored in one compressed
.npz per suite (`GOLDEN_FILE`, `THRESHOLD_FILE` under tests/data/). The golden and threshold
tests build their frames from these files (`frame`) and never call Mitsuba, so their numbers
depend on the tracer alone, on any CPU; the renderer is tested on its own against the same files
(`render_check`, tests/test_renderer.py).

One entry per scene and roughness bucket ("<scene>-<bucket>"): the one-layer GBuffer (every
channel of `gbuffer.LAYERS`, float32), `layer1.*` where a case traces two layers (added by
`gbuffer.with_layer1`), the probe at the camera where a case uses the probe fallback, and
references by seed. Each entry keeps the content keys it was rendered from: the frame spec's key
(`pipeline.FrameSpec.key`), the scene's content hash, the reference and probe cache keys. The
file's meta names the CPU, Mitsuba, Dr.Jit, the variant and the code version that wrote it.
"""
from __future__ import annotations

import datetime as _dt
import json
import platform
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..base.errors import SSCTError
from ..base.files import write_npz_atomic
from ..preflight import cpu_model  # noqa: F401  (its old home)

FORMAT_VERSION = 1
DATA_DIR = Path("tests") / "data"                      # relative to the repository root
GOLDEN_FILE = DATA_DIR / "golden_inputs.npz"            # GBuffers and probes of the golden cases
THRESHOLD_FILE = DATA_DIR / "threshold_inputs.npz"      # ... and references of the threshold cases
SCENES_FILE = DATA_DIR / "scene_gbuffers.npz"           # GBuffers of tests/test_trace_scenes.py (Dr.Jit vs numpy)
SCENES_RES = (64, 64)                                   # ... their size, roughness and samples
SCENES_ROUGHNESS = 0.1
SCENES_SPP = (4, 8)                                     # direct, albedo
REFERENCE_FIELDS = ("radiance", "variance", "onscreen", "screen", "screen_variance", "screen_ray", "spp")


def frame_id(case) -> str:
    """The entry a case reads: '<scene>-<bucket>' (every method, filter and march of a scene
    and bucket traces the same GBuffer)."""
    return f"{case.scene}-{case.bucket}"


@dataclass
class FrameInputs:
    """One entry: a one-layer GBuffer, its second layer (or None), probe (or None), references
    by seed, and the keys they were rendered from."""
    gbuffer: object                       # gbuffer.GBuffer, layer1 set where a case traces two layers
    probe: object = None                  # probe.Probe
    references: dict = field(default_factory=dict)   # seed -> reference.Reference
    keys: dict = field(default_factory=dict)         # spec / scene / probe / reference.<seed> -> key


@dataclass
class Needs:
    """What an entry must hold for a set of cases."""
    scene: str
    bucket: str
    roughness: float | None
    layer1: bool = False
    probe: bool = False


def needs(case_list) -> dict[str, Needs]:
    out: dict[str, Needs] = {}
    for c in case_list:
        n = out.setdefault(frame_id(c), Needs(c.scene, c.bucket, c.roughness))
        p = c.params()
        n.layer1 |= p.layers == 2
        n.probe |= p.fallback == "probe"
    return out


def spec_of(n: Needs, res, reference=None):
    """The pipeline.FrameSpec an entry is rendered from (CI GBuffer and probe settings)."""
    from ..pipeline import CI_GBUFFER, CI_PROBE, CI_REFERENCE, FrameSpec
    return FrameSpec(scene=n.scene, roughness=n.roughness, res=tuple(res), gbuffer=CI_GBUFFER,
                     reference=reference or CI_REFERENCE, probe=CI_PROBE)


def render(case_list, res, seeds=(), progress=None) -> dict[str, FrameInputs]:
    """Render every entry `case_list` reads at `res` with Mitsuba: the GBuffer (and the second
    layer, probe where needed) and, for each of `seeds`, the reference (CI_REFERENCE at that seed;
    no cache: the stored file is the cache)."""
    from ..gbuffer import render_gbuffer, with_layer1
    from ..pipeline import CI_REFERENCE
    from ..preflight import check_spec
    from ..probe import get_probe
    from ..reference import render_reference
    from ..reference import cache_key as reference_key
    from ..scenes import load_scene
    import copy
    import tempfile
    todo = needs(case_list)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:       # the probe's cache: private, dropped
        for i, (fid, n) in enumerate(todo.items()):
            spec = spec_of(n, res)
            check_spec(spec, reference=bool(seeds))
            loaded = load_scene(n.scene, {}, n.roughness)
            g = render_gbuffer(loaded, *spec.res, direct_spp=spec.gbuffer.direct_spp,
                               albedo_spp=spec.gbuffer.albedo_spp, seed=spec.gbuffer.seed)
            keys = {"spec": spec.key, "scene": str(g.scene.get("hash"))}
            refs = {}
            for s in seeds:
                rp = replace(CI_REFERENCE, seed=int(s))
                refs[int(s)] = render_reference(loaded, g, rp)
                keys[f"reference.{int(s)}"] = reference_key(g, rp)
            probe = None
            if n.probe:
                probe, _ = get_probe(loaded, g, spec.probe, cache_dir=tmp)
                keys["probe"] = str(probe.info.get("cache_key"))
            if n.layer1:
                g = with_layer1(loaded, copy.copy(g))
                g.meta = dict(g.meta)
            g.meta = {k: v for k, v in g.meta.items() if not k.endswith("_s")}   # no timings: stable bytes
            out[fid] = FrameInputs(g, probe, refs, keys)
            if progress:
                progress(i + 1, len(todo), f"inputs {fid} {res[0]}x{res[1]}")
    return out


def render_scene_gbuffers(scenes=None, res=SCENES_RES, roughness=SCENES_ROUGHNESS, spp=SCENES_SPP,
                          progress=None) -> dict[str, FrameInputs]:
    """One GBuffer per built-in scene (default: `scenes.MARCH_SCENES`) at `roughness` (scenes
    without roughness keys keep their own), entries named by the scene."""
    from ..gbuffer import render_gbuffer
    from ..gbuffer.settings import GBufferSettings
    from ..pipeline import FrameSpec
    from ..scenes import BUILTIN, MARCH_SCENES, load_scene
    out = {}
    scenes = list(scenes or MARCH_SCENES)
    for i, name in enumerate(scenes):
        a = roughness if BUILTIN[name].has_roughness_axis else None
        g = render_gbuffer(load_scene(name, {}, a), *res, direct_spp=spp[0], albedo_spp=spp[1])
        g.meta = {k: v for k, v in g.meta.items() if not k.endswith("_s")}
        spec = FrameSpec(scene=name, roughness=a, res=tuple(res),
                         gbuffer=GBufferSettings(direct_spp=spp[0], albedo_spp=spp[1]))
        out[name] = FrameInputs(g, keys={"spec": spec.key, "scene": str(g.scene.get("hash"))})
        if progress:
            progress(i + 1, len(scenes), f"inputs {name} {res[0]}x{res[1]}")
    return out


def scene_gbuffer(name: str, path=None):
    """A copy of the committed GBuffer of a built-in scene (`SCENES_FILE`, no Mitsuba)."""
    import copy
    path = path or Path(__file__).resolve().parents[2] / SCENES_FILE
    _, store = load(path)
    if name not in store:
        raise SSCTError(f"{path}: no entry '{name}' (rewrite the inputs with `ssct thresholds update`)")
    return copy.deepcopy(store[name].gbuffer)


def _put(arrays: dict, prefix: str, name: str, a) -> None:
    if a is not None:
        arrays[f"{prefix}/{name}"] = np.ascontiguousarray(a)


def save(path, inputs: dict[str, FrameInputs], res, seeds, command: str = "") -> Path:
    """One compressed .npz: per entry its arrays and a JSON record, and the file's 'meta'
    (written to a temporary name and renamed)."""
    import drjit as dr
    import mitsuba as mi
    from ..base import llvm_target
    from ..sweeps import code_version
    path = Path(path)
    arrays, entries = {}, {}
    for fid, fi in inputs.items():
        g = fi.gbuffer
        for name, a in g.channels().items():
            _put(arrays, fid, f"gbuffer/{name}", a.astype(np.float32))
        if fi.probe is not None:
            _put(arrays, fid, "probe/radiance", fi.probe.radiance.astype(np.float32))
            _put(arrays, fid, "probe/distance", fi.probe.distance.astype(np.float32))
        for s, ref in fi.references.items():
            for f in REFERENCE_FIELDS:
                a = getattr(ref, f)
                _put(arrays, fid, f"reference.{s}/{f}", None if a is None else a.astype(np.float32))
            _put(arrays, fid, f"reference.{s}/glossy", np.packbits(ref.glossy))
        entries[fid] = {"camera": json.loads(g.camera.to_json()), "scene": g.scene, "meta": g.meta,
                        "layers": g.layers, "keys": fi.keys,
                        "probe": None if fi.probe is None else {
                            "position": [float(c) for c in fi.probe.position], "info": fi.probe.info},
                        "references": {str(s): r.info for s, r in fi.references.items()}}
    meta = {"format": FORMAT_VERSION, "res": f"{res[0]}x{res[1]}", "seeds": [int(s) for s in seeds],
            "command": command, "code_version": code_version(),
            "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "cpu": cpu_model(), "machine": platform.machine(), "llvm_target": llvm_target.describe(),
            "mitsuba": mi.__version__, "drjit": dr.__version__, "variant": mi.variant(),
            "entries": entries}
    return write_npz_atomic(path, arrays, meta)


_LOADED: dict = {}       # resolved path -> (mtime, meta, {entry: FrameInputs}), per process


def load(path) -> tuple[dict, dict[str, FrameInputs]]:
    """(meta, {entry id: FrameInputs}) of a committed-inputs file; errors name the file and the
    entry or array."""
    from ..gbuffer.camera import Camera
    from ..gbuffer import LAYER1, LAYER1_PREFIX, LAYERS, GBuffer, Layer1, channel_names
    from ..probe import Probe
    from ..reference import Reference
    path = Path(path).resolve()
    if not path.is_file():
        raise SSCTError(f"{path}: no committed inputs (write them with `ssct thresholds update`)")
    mtime = path.stat().st_mtime_ns
    if path in _LOADED and _LOADED[path][0] == mtime:
        return _LOADED[path][1], _LOADED[path][2]
    try:
        z = np.load(path)
        meta = json.loads(bytes(z["meta"]).decode())
        arrays = {k: z[k] for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError) as e:
        raise SSCTError(f"{path}: not a committed-inputs file ({e})") from None
    if meta.get("format") != FORMAT_VERSION:
        raise SSCTError(f"{path}: format {meta.get('format')!r}, this code reads {FORMAT_VERSION} "
                        "(rewrite it with `ssct thresholds update`)")

    def get(fid, name):
        k = f"{fid}/{name}"
        if k not in arrays:
            raise SSCTError(f"{path}: entry '{fid}' lacks array '{name}'")
        return arrays[k]

    def stack(fid, prefix, layer, comps):
        names = channel_names(prefix + layer, comps)
        a = [get(fid, f"gbuffer/{n}") for n in names]
        return a[0] if len(a) == 1 else np.stack(a, axis=-1)

    out = {}
    for fid, e in meta["entries"].items():
        camera = Camera.from_json(json.dumps(e["camera"]), where=f"{path}: entry '{fid}' camera")
        g = GBuffer(camera=camera, scene=e["scene"], meta=e["meta"],
                    **{layer: stack(fid, "", layer, comps) for layer, comps in LAYERS.items()})
        if e["layers"] == 2:
            g.layer1 = Layer1(**{layer: stack(fid, LAYER1_PREFIX, layer, comps) for layer, comps in LAYER1.items()})
        probe = None
        if e["probe"] is not None:
            probe = Probe(radiance=get(fid, "probe/radiance"), distance=get(fid, "probe/distance"),
                          position=np.asarray(e["probe"]["position"], np.float64), info=e["probe"]["info"])
        refs = {}
        for s, info in e["references"].items():
            pre = f"reference.{s}"
            opt = {f: arrays.get(f"{fid}/{pre}/{f}") for f in REFERENCE_FIELDS[2:]}
            glossy = np.unpackbits(get(fid, f"{pre}/glossy"))[: g.height * g.width].reshape(g.height, g.width) > 0
            refs[int(s)] = Reference(radiance=get(fid, f"{pre}/radiance"), variance=get(fid, f"{pre}/variance"),
                                     glossy=glossy, full=None, info=info, **opt)
        out[fid] = FrameInputs(g, probe, refs, e["keys"])
    _LOADED[path] = (mtime, meta, out)
    return meta, out


def check_covers(path, case_list, res, seeds=()) -> None:
    """A one-line error unless the file holds every entry, layer, probe and seed `case_list` reads
    at `res`."""
    meta, store = load(path)
    if meta["res"] != f"{res[0]}x{res[1]}":
        raise SSCTError(f"{path}: inputs at {meta['res']}, the cases are traced at {res[0]}x{res[1]} "
                        "(rewrite them with `ssct thresholds update`)")
    for fid, n in needs(case_list).items():
        if fid not in store:
            raise SSCTError(f"{path}: no entry '{fid}' (rewrite the inputs with `ssct thresholds update`)")
        fi = store[fid]
        if n.layer1 and fi.gbuffer.layer1 is None:
            raise SSCTError(f"{path}: entry '{fid}' has no second layer, a '-layers2' case traces one")
        if n.probe and fi.probe is None:
            raise SSCTError(f"{path}: entry '{fid}' has no probe, a '-probe' case uses one")
        missing = [s for s in seeds if int(s) not in fi.references]
        if missing:
            raise SSCTError(f"{path}: entry '{fid}' has no reference of seed {missing[0]} "
                            f"(it holds seeds {sorted(fi.references)})")


_FRAMES: dict = {}      # (path, entry, seed, layers) -> (the loaded FrameInputs, its pipeline.Frame), per process


def frame(path, case, seed: int | None = None):
    """The pipeline.Frame of a case from a committed-inputs file, made without Mitsuba: its
    GBuffer (with the second layer only where the case traces two), the probe, and the reference
    of `seed` (None: no reference). The frame's spec is the one the entry was rendered from."""
    import copy
    from ..pipeline import CI_REFERENCE, Frame, frame_masks
    from ..trace import composite_base
    meta, store = load(path)
    fid = frame_id(case)
    layers = case.params().layers
    if fid not in store:
        raise SSCTError(f"{path}: no entry '{fid}' (rewrite the inputs with `ssct thresholds update`)")
    fi = store[fid]
    key = (str(Path(path).resolve()), fid, seed, layers)
    hit = _FRAMES.get(key)
    if hit is not None and hit[0] is fi:      # the entry as loaded now: a rewritten file is read again
        return hit[1]
    g = fi.gbuffer
    if layers == 1 and g.layer1 is not None:
        g = copy.copy(g)
        g.layer1 = None
    elif layers == 2 and g.layer1 is None:
        raise SSCTError(f"{path}: entry '{fid}' has no second layer, case {case.id} traces one")
    ref = None
    if seed is not None:
        if int(seed) not in fi.references:
            raise SSCTError(f"{path}: entry '{fid}' has no reference of seed {seed} "
                            f"(it holds seeds {sorted(fi.references)})")
        ref = fi.references[int(seed)]
    n = Needs(case.scene, case.bucket, case.roughness)
    spec = spec_of(n, (g.width, g.height), replace(CI_REFERENCE, seed=int(seed or 0)))
    spec = replace(spec, gbuffer=replace(spec.gbuffer, layers=layers))
    f = Frame(spec=spec, gbuffer=g, reference=ref, masks=None if ref is None else frame_masks(ref),
              base=composite_base(g), scene_name=str(g.scene.get("name", case.scene)),
              content_hash=str(g.scene.get("hash", "")), overrides=dict(g.scene.get("overrides", {})),
              reference_cached=True, probe=fi.probe, loaded=None)
    _FRAMES[key] = (fi, f)
    return f


def write(path, case_list, res, seeds=(), progress=None, command: str = "") -> Path:
    """Render the inputs of `case_list` and write them to `path`; entries of other cases already
    in the file are kept (an update of some scenes)."""
    new = render(case_list, res, seeds, progress)
    old = {}
    if Path(path).is_file():
        try:
            meta, old = load(path)
            if meta["res"] != f"{res[0]}x{res[1]}" or sorted(meta["seeds"]) != sorted(int(s) for s in seeds):
                old = {}
        except SSCTError:
            old = {}
    _LOADED.pop(Path(path).resolve(), None)
    return save(path, {**old, **new}, res, seeds, command)
