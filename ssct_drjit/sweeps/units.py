"""What a configuration runs on: its frame or path spec (`frame_spec`), prepared once per group
(`prepare_group`), its TraceParams (`config_params`) and the code version rows record."""
from __future__ import annotations

import subprocess
from dataclasses import replace
from pathlib import Path
from ..pipeline import RUN_GBUFFER, SWEEP_REFERENCE, FrameSpec
from ..probe import ProbeParams
from ..trace.params import TraceParams

from . import axes as A
from .config import Config, Sweep


def code_version() -> str:
    """git describe of the package's checkout, else the package version."""
    from ..base.version import __version__
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            return f"{__version__}+{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__


def frame_spec(sweep: Sweep, c: Config):
    """The pipeline.FrameSpec of a configuration's group (its [gbuffer], [reference] and [probe]
    settings); for a path configuration the `paths.PathSpec` of that frame and its motion."""
    gb = dict(sweep.gbuffer)
    if "layers" not in gb and any(dict(x.quality).get("layers", 1) == 2 for x in sweep.configs):
        gb["layers"] = 2      # 1- and 2-layer configurations share the frame, its reference and masks
    spec = FrameSpec(**c.frame_values(), gbuffer=replace(RUN_GBUFFER, **gb),
                     reference=replace(SWEEP_REFERENCE, **sweep.reference), probe=ProbeParams(**sweep.probe))
    if not c.path:
        return spec
    from ..paths import PathParams, PathSpec
    return PathSpec(spec, PathParams(**dict(c.path)))


def still_spec(spec) -> FrameSpec:
    """A group's frame spec, or for a path the FrameSpec of its first frame (the unit's `still`)."""
    return spec.still


def prepare_group(sweep: Sweep, spec, cache_dir=None, variant: str | None = None):
    """A group's prepared frame (`pipeline.prepare_frame`), or its prepared path (`paths.prepare_path`,
    with probes where a configuration of the sweep falls back to one)."""
    from ..pipeline import prepare_frame
    if isinstance(spec, FrameSpec):
        return prepare_frame(spec, cache_dir=cache_dir, variant=variant)
    from ..paths import prepare_path
    probe = any(dict(c.quality).get("fallback") == "probe" for c in sweep.configs)
    return prepare_path(spec, cache_dir=cache_dir, variant=variant, with_probe=probe)


def config_params(c: Config) -> TraceParams:
    """The TraceParams a configuration traces with: its trace axes' values (filter, cone mapping,
    `axes.AXES`) and [quality] values."""
    v = c.axis_values()
    return TraceParams(**{f: v[f] for f in A.trace_fields()}, **dict(c.quality))
