"""Built-in scene GBuffers rendered once per test session (each caller gets its own copy)."""
import copy
from functools import lru_cache

from ssct_drjit.gbuffer import render_gbuffer
from ssct_drjit.scenes import BUILTIN, load_scene


@lru_cache(maxsize=None)
def _render(name, width, height, roughness, direct_spp, albedo_spp):
    rough = roughness if BUILTIN[name].has_roughness_axis else None   # roughness-map has its own
    return render_gbuffer(load_scene(name, roughness=rough), width, height,
                          direct_spp=direct_spp, albedo_spp=albedo_spp)


def builtin_gbuffer(name, width, height, roughness=0.1, direct_spp=4, albedo_spp=8):
    """GBuffer of a built-in scene at `roughness` (ignored for scenes without roughness keys)."""
    return copy.deepcopy(_render(name, width, height, roughness, direct_spp, albedo_spp))
