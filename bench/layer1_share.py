"""How much of each frame's glossy reference radiance a second depth layer makes visible.

    python bench/layer1_share.py [--config bench/configs/layers.toml] [--scenes ...]

For each frame of the sweep config (its GBuffer with both layers, its cached reference), the
same reference with one layer (the same samples: only the `onscreen` share differs, rendered
when not cached), and per frame: the radiance-weighted share of the glossy pixels' reference
whose secondary hit is on layer 0, on layer 1 (the gain of a second layer), and off screen.
Writes nothing; prints a Markdown table.
"""
from __future__ import annotations

import copy
import sys

import numpy as np

from _common import parser


def main(argv=None) -> int:
    ap = parser(__doc__)
    ap.add_argument("--config", default="bench/configs/layers.toml")
    ap.add_argument("--scenes", nargs="*", default=None)
    a = ap.parse_args(argv)
    import ssct_drjit  # noqa: F401
    from ssct_drjit.pipeline import prepare_frame
    from ssct_drjit.reference import get_reference
    from ssct_drjit.sweeps import frame_spec, load_config
    sw = load_config(a.config)
    specs = {}
    for c in sw.configs:
        if a.scenes and c.scene not in a.scenes:
            continue
        specs.setdefault(frame_spec(sw, c), None)
    print("| scene | alpha | on layer 0 | on layer 1 (a second layer's gain) | off screen |")
    print("|---|---|---|---|---|")
    for spec in specs:
        f = prepare_frame(spec, with_probe=False)
        one = copy.copy(f.gbuffer)
        one.layer1 = None
        ref1, _ = get_reference(f.loaded, one, spec.reference)
        lum = f.reference.radiance.mean(-1)[f.reference.glossy].astype(np.float64)
        s2 = f.reference.onscreen[f.reference.glossy]
        s1 = ref1.onscreen[f.reference.glossy]
        tot = lum.sum()
        on0, on01 = (lum * s1).sum() / tot, (lum * s2).sum() / tot
        print(f"| {spec.scene} | {spec.roughness if spec.roughness is not None else 'scene'} | "
              f"{on0:.3f} | {on01 - on0:.4f} | {1 - on01:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
