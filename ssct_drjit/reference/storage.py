"""References on disk: the content key (`keys.CACHED['reference']`), the EXR/JSON files and the
cache that renders a missing reference once."""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..base.errors import SSCTError
from ..base.exr import read_exr, write_exr
from ..base.files import write_text_atomic
from ..gbuffer import GBuffer
from .params import REFERENCE_VERSION, Reference, ReferenceParams
from .render import render_reference


def reference_key(scene_hash, overrides: dict, camera_json: str, params: ReferenceParams, layers: int = 1) -> str:
    """The reference's content key (`keys.CACHED['reference']`: its code included): the scene's
    content, the overrides, the camera, the parameters, Mitsuba's version and the variant. Not
    the LLVM target: instruction sets move a reference by float rounding, far below its stated
    noise."""
    import mitsuba as mi

    from ..base import keys
    payload = {"version": REFERENCE_VERSION, "scene": scene_hash, "overrides": dict(overrides or {}),
               "camera": json.loads(camera_json), "params": asdict(params), "mitsuba": mi.__version__,
               "variant": mi.variant()}
    if layers == 2:
        payload["layers"] = 2     # `onscreen` counts layer-1 hits too (one-layer keys unchanged)
    return keys.CACHED["reference"].key(payload)


def cache_key(gbuffer: GBuffer, params: ReferenceParams) -> str:
    """`reference_key` of a GBuffer's scene, camera and layers."""
    return reference_key(gbuffer.scene.get("hash"), gbuffer.scene.get("overrides", {}), gbuffer.camera.to_json(),
                         params, 2 if gbuffer.layer1 is not None else 1)


def default_cache_dir() -> Path:
    """The cache root (`keys.default_root`)."""
    from ..base.keys import default_root
    return default_root()



# --------------------------------------------------------------------------- files
SCREEN_CHANNELS = ("screen", "screen_variance", "screen_ray")   # Reference fields stored as <name>.R/G/B


def save_reference(ref: Reference, outdir: str | Path) -> dict[str, Path]:
    """reference.exr (R,G,B, variance.R/G/B, onscreen, glossy, spp, screen.R/G/B,
    screen_variance.R/G/B, screen_ray.R/G/B), full.exr, reference.json."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    ch = {c: ref.radiance[..., i] for i, c in enumerate("RGB")}
    ch.update({f"variance.{c}": ref.variance[..., i] for i, c in enumerate("RGB")})
    ch["onscreen"] = ref.onscreen
    ch["glossy"] = ref.glossy.astype(np.float32)
    if ref.spp is not None:
        ch["spp"] = ref.spp
    for name in SCREEN_CHANNELS:
        a = getattr(ref, name)
        if a is not None:
            ch.update({f"{name}.{c}": a[..., i] for i, c in enumerate("RGB")})
    attrs = {"ssct.reference": json.dumps(ref.info)}
    paths = {"reference.exr": write_exr(out / "reference.exr", ch, attrs)}
    if ref.full is not None:
        paths["full.exr"] = write_exr(out / "full.exr", {c: ref.full[..., i] for i, c in enumerate("RGB")})
    paths["reference.json"] = write_text_atomic(out / "reference.json", json.dumps(ref.info, indent=2))
    return paths


def load_reference(path: str | Path) -> Reference:
    """Read a reference folder (or its reference.exr), validating channels."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    exr = folder / "reference.exr" if path.is_dir() else path
    ch, header = read_exr(exr)
    need = ["R", "G", "B", "variance.R", "variance.G", "variance.B", "onscreen", "glossy"]
    for name in need:
        if name not in ch:
            raise SSCTError(f"{exr}: channel '{name}' is missing (not an ssct reference?)")
    rgb = np.stack([ch[c] for c in "RGB"], -1).astype(np.float32)
    var = np.stack([ch[f"variance.{c}"] for c in "RGB"], -1).astype(np.float32)
    full = None
    if (folder / "full.exr").is_file():
        fch, _ = read_exr(folder / "full.exr")
        full = np.stack([fch[c] for c in "RGB"], -1).astype(np.float32)
    info = json.loads(str(header.get("ssct.reference", "{}")))
    extra = {}
    for name in SCREEN_CHANNELS:
        have = [f"{name}.{c}" in ch for c in "RGB"]
        if any(have) and not all(have):
            raise SSCTError(f"{exr}: channel '{name}.{'RGB'[have.index(False)]}' is missing")
        if all(have):
            extra[name] = np.stack([ch[f"{name}.{c}"] for c in "RGB"], -1).astype(np.float32)
    if "spp" in ch:
        extra["spp"] = ch["spp"].astype(np.float32)
    return Reference(radiance=rgb, variance=var, onscreen=ch["onscreen"].astype(np.float32),
                     glossy=ch["glossy"] > 0.5, full=full, info=info, **extra)


class ReferenceResult(NamedTuple):
    """What `get_reference` returns (a named pair: `ref, cached = get_reference(...)` works)."""
    reference: "Reference"
    from_cache: bool


def get_reference(loaded, gbuffer: GBuffer, params: ReferenceParams | None = None,
                  cache_dir: str | Path | None = None, progress=None) -> ReferenceResult:
    """The cached reference for (scene, overrides, camera, params, Mitsuba), rendering it if
    missing. Returns ReferenceResult(reference, from_cache)."""
    params = (params or ReferenceParams()).validate()
    from ..base import keys
    key = cache_key(gbuffer, params)
    folder = keys.location("reference", key, cache_dir)
    if keys.is_cached("reference", key, cache_dir):
        ref = load_reference(folder)
        if ref.radiance.shape[:2] == (gbuffer.height, gbuffer.width):
            ref.info["cache_key"] = key
            return ReferenceResult(ref, True)
    ref = render_reference(loaded, gbuffer, params, progress=progress)
    ref.info["cache_key"] = key
    tmp = folder.with_name(folder.name + f".tmp{os.getpid()}")
    try:
        clean_stale_entries(folder.parent)
        if tmp.exists():
            shutil.rmtree(tmp)
        save_reference(ref, tmp)
        folder.parent.mkdir(parents=True, exist_ok=True)
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except (OSError, SSCTError) as e:     # a full or read-only cache: the reference is still this run's
        shutil.rmtree(tmp, ignore_errors=True)
        keys.warn_uncached(folder.parent, e, "reference")
    return ReferenceResult(ref, False)


def clean_stale_entries(folder: Path) -> list[Path]:
    """Remove the `<key>.tmpPID` entries of `folder` whose writer on this machine is gone (a
    killed process, a full disk): a partial entry is never read, and never left behind."""
    removed = []
    if not folder.is_dir():
        return removed
    for p in folder.glob("*.tmp*"):
        pid = p.name.rsplit(".tmp", 1)[-1].split("-")[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
            continue                      # its writer still runs
        except ProcessLookupError:
            pass
        except (PermissionError, OverflowError):
            continue
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed
