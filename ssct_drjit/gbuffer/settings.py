"""The GBuffer's sampling settings: samples per pixel of `direct` and the albedos, their seed and
the depth layers. A leaf module (no Mitsuba import), so that `gbuffer.render_gbuffer`, the
`ssct_gbuffer` integrator and the commands' settings (`pipeline.RUN_GBUFFER`, ...) take their
defaults from one declaration.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..base.errors import SSCTError

DEPTH_LAYERS = (1, 2)     # layer counts: layer 0 alone, or with the second surface behind it (layer 1)


@dataclass(frozen=True)
class GBufferSettings:
    """Monte Carlo samples per pixel of the GBuffer's `direct` and albedo channels, their seed and
    the depth layers. The field defaults (`DEFAULT_GBUFFER`) are `gbuffer.render_gbuffer`'s and
    the `ssct_gbuffer` integrator's; the commands start from `pipeline.RUN_GBUFFER`."""
    direct_spp: int = field(default=64, metadata={"help": "emitter+BSDF sample pairs of the `direct` channel"})
    albedo_spp: int = field(default=64, metadata={"help": "BSDF samples of the albedo channels"})
    seed: int = field(default=0, metadata={"help": "random seed of the GBuffer's samples"})
    layers: int = field(default=1, metadata={"help": "depth layers: 2 adds the second surface along each camera ray (layer1.* channels)"})

    def validate(self) -> "GBufferSettings":
        if int(self.direct_spp) < 1 or int(self.albedo_spp) < 1:
            raise SSCTError(f"gbuffer: direct_spp and albedo_spp must be >= 1, got "
                            f"{self.direct_spp}, {self.albedo_spp}")
        if isinstance(self.layers, bool) or self.layers not in DEPTH_LAYERS:
            raise SSCTError(f"gbuffer: layers must be 1 or 2, got {self.layers!r}")
        return self

    def key_dict(self) -> dict:
        """The settings as they enter `pipeline.FrameSpec.key`: `layers` only when it is 2, so a
        one-layer frame's key (and the references cached under it) does not depend on the field."""
        d = asdict(self)
        if d["layers"] == 1:
            del d["layers"]
        return d


DEFAULT_GBUFFER = GBufferSettings()     # what render_gbuffer(loaded, W, H) renders with
