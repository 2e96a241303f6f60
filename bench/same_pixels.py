"""A GBuffer, a reference and a probe of `spheres` and `corridor` (48x36, CI settings), rendered by
the tree this runs from, into OUT.npz: run it from two checkouts (PYTHONPATH=<checkout>) and
compare the files to show a refactor renders identical pixels.

    PYTHONPATH=. python bench/same_pixels.py OUT.npz
"""
import sys  # no _common: it would put this checkout ahead of $PYTHONPATH's
if len(sys.argv) != 2 or sys.argv[1].startswith("-") or not sys.argv[1].endswith(".npz"):
    sys.exit(__doc__.strip() if len(sys.argv) > 1 and sys.argv[1] in ("-h", "--help") else "usage: same_pixels.py OUT.npz")
import numpy as np
import ssct_drjit
ssct_drjit.use_variant()
from ssct_drjit.gbuffer import render_gbuffer
from ssct_drjit.reference import render_reference
from ssct_drjit.probe import render_probe, ProbeParams
from ssct_drjit.pipeline import CI_GBUFFER, CI_REFERENCE
from ssct_drjit.scenes import load_scene
out = {}
for name in ("spheres", "corridor"):
    s = load_scene(name)
    g = render_gbuffer(s, 48, 36, direct_spp=CI_GBUFFER.direct_spp, albedo_spp=CI_GBUFFER.albedo_spp, layers=2)
    out[f"{name}/depth"], out[f"{name}/direct"] = g.depth, g.direct
    r = render_reference(s, g, CI_REFERENCE)
    out[f"{name}/ref"], out[f"{name}/var"], out[f"{name}/screen"] = r.radiance, r.variance, r.screen
    p = render_probe(s, ProbeParams(res=16, spp=4))
    out[f"{name}/probe"] = p.radiance
np.savez(sys.argv[1], **out)
