"""Images of a trace: the composite a viewer sees, sRGB previews, EXR/PNG files."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import prefilter as pf
from ..base.srgb import srgb_encode
from .params import TraceResult


def composite_base(gbuffer) -> np.ndarray:
    """HxWx3 float64 emission + direct (non-finite values as 0): what the reflection is added to."""
    return (pf.sanitize_channel("emission", gbuffer.emission).astype(np.float64)
            + pf.sanitize_channel("direct", gbuffer.direct).astype(np.float64))


def composite(gbuffer, result: TraceResult) -> np.ndarray:
    """HxWx3 final radiance: emission + direct + reflection (non-finite inputs count as 0)."""
    return (composite_base(gbuffer) + result.reflection).astype(np.float32)


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear HxWx3 -> 8-bit sRGB (clipped to [0, 1], sRGB transfer curve)."""
    x = np.clip(np.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    return np.round(srgb_encode(x) * 255.0).astype(np.uint8)


def write_png(path: Path, rgb: np.ndarray) -> Path:
    """An sRGB 8-bit PNG preview of a linear HxWx3 image, written atomically (a full disk
    leaves no truncated PNG)."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..base.files import write_bytes_atomic
    buf = io.BytesIO()
    plt.imsave(buf, to_srgb8(rgb), format="png")
    return write_bytes_atomic(Path(path), buf.getvalue())


def write_trace_outputs(gbuffer, result: TraceResult, outdir) -> dict[str, Path]:
    """Write reflection.exr (R, G, B, confidence, hit.u, hit.v, steps), composite.exr (R, G, B)
    and sRGB previews reflection.png / composite.png into `outdir`. Returns name -> path."""
    from ..base.exr import write_exr

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    attrs = {"ssct.trace.params": json.dumps(result.params),
             "ssct.trace.timings": json.dumps(result.timings),
             "ssct.scene": json.dumps(getattr(gbuffer, "scene", {}) or {}),
             "ssct.camera": gbuffer.camera.to_json()}
    r = result.reflection
    refl = write_exr(outdir / "reflection.exr", {
        "R": r[..., 0], "G": r[..., 1], "B": r[..., 2],
        "confidence": result.confidence, "hit.u": result.hit_u, "hit.v": result.hit_v,
        "steps": result.steps.astype(np.float32)}, attrs)
    comp = composite(gbuffer, result)
    compo = write_exr(outdir / "composite.exr",
                      {"R": comp[..., 0], "G": comp[..., 1], "B": comp[..., 2]}, attrs)
    return {"reflection.exr": refl, "composite.exr": compo,
            "reflection.png": write_png(outdir / "reflection.png", r),
            "composite.png": write_png(outdir / "composite.png", comp)}
