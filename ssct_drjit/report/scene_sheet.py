"""A contact sheet of the built-in scenes: each one's GBuffer colour (emission + direct) with
SSCT's glossy reflection added (MIP, the default parameters), at alpha 0.1 where the scene has a
roughness axis, tone-mapped and labelled with its name and content class; beside it a Markdown
table of the library (class, description, the photographs' licences).

    ssct scene sheet [-o docs/scenes.png] [--res 192x144]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..base.srgb import srgb_encode

SHEET_ROUGHNESS = 0.1
COLUMNS = 4


def tonemap(rgb: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """Linear radiance to 8-bit sRGB: exposure, Reinhard on luminance, the sRGB curve."""
    x = np.maximum(np.asarray(rgb, np.float64) * exposure, 0.0)
    lum = x @ np.array([0.2126, 0.7152, 0.0722])
    x = x / (1.0 + lum[..., None])
    x = srgb_encode(x)
    return (np.clip(x, 0, 1) * 255 + 0.5).astype(np.uint8)


def render_tile(name: str, res, spp: int = 16) -> np.ndarray:
    """The composite of one built-in scene, HxWx3 linear."""
    from ..gbuffer import render_gbuffer
    from ..scenes import BUILTIN, load_scene
    from ..trace import TraceParams, trace
    spec = BUILTIN[name]
    loaded = load_scene(name, roughness=SHEET_ROUGHNESS if spec.has_roughness_axis else None)
    g = render_gbuffer(loaded, res[0], res[1], direct_spp=spp, albedo_spp=spp)
    refl = trace(g, TraceParams()).reflection
    return g.emission + g.direct + refl


def contact_sheet(res=(192, 144), names=None, log=sys.stderr) -> tuple[np.ndarray, list[str]]:
    """(the sheet as 8-bit RGB, the scenes left out with why)."""
    from PIL import Image, ImageDraw
    from ..scenes import BUILTIN, assets_missing
    names = list(names or BUILTIN)
    tiles, skipped = [], []
    for n in names:
        why = assets_missing(n)
        if why:
            skipped.append(why)
            continue
        print(f"sheet: {n}", file=log, flush=True)
        img = Image.fromarray(tonemap(render_tile(n, res)))
        d = ImageDraw.Draw(img)
        label = f"{n} ({BUILTIN[n].content})"
        d.rectangle([0, 0, 7 * len(label) + 6, 14], fill=(0, 0, 0))
        d.text((3, 1), label, fill=(255, 255, 255))
        tiles.append(np.asarray(img))
    rows = [tiles[i:i + COLUMNS] for i in range(0, len(tiles), COLUMNS)]
    blank = np.zeros_like(tiles[0])
    sheet = np.concatenate([np.concatenate(r + [blank] * (COLUMNS - len(r)), 1) for r in rows], 0)
    return sheet, skipped


def library_md(image: str, res, skipped) -> str:
    """The library as a Markdown table under the sheet, with the photographs' licences."""
    from ..scenes import BUILTIN
    from ..scenes.content import PHOTOS
    lines = ["# The built-in scenes", "", f"![contact sheet]({image})", "",
             f"Each tile: GBuffer colour (emission + direct) plus SSCT's glossy reflection (MIP, default "
             f"parameters), {res[0]}x{res[1]}, alpha {SHEET_ROUGHNESS} where the scene has a roughness axis, "
             "Reinhard tone map. Made by `ssct scene sheet -o docs/scenes.png`.", "",
             "| scene | content | library | description |", "|---|---|---|---|"]
    for s in BUILTIN.values():
        extra = " Reads ../shared/scenes/assets." if s.assets else ""
        lines.append(f"| {s.name} | {s.content} | {s.library} | {s.description}.{extra} |")
    lines += ["", "`core`: the library the CI cases, golden outputs and thresholds are measured on. "
              "`content`: scenes with real content, in the content sweep.", "",
              "Photographs and textures (scikit-image's `skimage.data`, shipped in its wheel):", ""]
    lines += [f"- `{k}`: {v}" for k, v in PHOTOS.items()]
    if skipped:
        lines += ["", "Not on this sheet: " + "; ".join(skipped) + "."]
    return "\n".join(lines) + "\n"


def write_sheet(output: str | Path, res=(192, 144)) -> list[Path]:
    """The sheet (PNG) and its page (the same name, .md)."""
    import imageio.v3 as iio

    from ..base.files import write_bytes_atomic, write_text_atomic
    out = Path(output)
    sheet, skipped = contact_sheet(res)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out, iio.imwrite("<bytes>", sheet, extension=".png"))
    md = out.with_suffix(".md")
    write_text_atomic(md, library_md(out.name, res, skipped))
    return [out, md]
