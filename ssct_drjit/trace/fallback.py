"""The reflection-probe fallback: a probe's pre-filtered levels, cached per process, and its
radiance blended in where the screen-space hit's confidence is below 1."""
from __future__ import annotations

import os
from dataclasses import dataclass

from ..base.errors import SSCTError
from ..base.settings import choice, setting

FALLBACKS = ("none", "probe")               # Settings.fallback


@dataclass
class Settings:
    """The fallback's settings (TraceParams fields): what misses reflect."""
    fallback: str = setting("none", "what misses reflect: 'none' (black, as the poster) or 'probe' (the pre-filtered reflection probe, blended by 1 - confidence)", FALLBACKS, place=25)
    probe_parallax: bool = setting(True, "probe: correct lookup directions by the probe's distances (off: an infinitely distant probe)", place=26)

    def check(self) -> None:
        choice("fallback", self.fallback, FALLBACKS)
        if not isinstance(self.probe_parallax, bool):
            raise SSCTError(f"probe_parallax: must be true or false, got {self.probe_parallax!r}")

_PROBES: dict = {}
_PROBE_FILES: dict = {}


def probe_radiance(T, probe_view, P, R, alpha, active, parallax: bool):
    """The probe's radiance along R from the view point P at GGX alpha (`probe.lookup`)."""
    from ..probe import lookup
    return lookup(T, probe_view, P, R, alpha, active, parallax)


def resolve_probe(probe, precision: str):
    """A PrefilteredProbe in the trace's precision, from a Probe, a PrefilteredProbe or a path."""
    from .. import probe as pr
    if probe is None:
        raise SSCTError("fallback: 'probe' needs a probe (trace(..., probe=...), --probe FILE)")
    if isinstance(probe, (str, bytes)) or hasattr(probe, "__fspath__"):
        probe = _loaded_probe(probe)
    if isinstance(probe, pr.Probe):
        probe = prefiltered_probe(probe, precision)
    if not isinstance(probe, pr.PrefilteredProbe):
        raise SSCTError(f"probe: expected a probe.Probe or probe.PrefilteredProbe, got {type(probe).__name__}")
    if probe.precision != precision:
        raise SSCTError(f"probe: pre-filtered in precision '{probe.precision}', the trace uses '{precision}'")
    return probe


def _loaded_probe(path):
    """A probe file, loaded once per (path, modification time), so a path given to every
    `trace` call is not read and GGX-convolved again on every frame."""
    from .. import probe as pr
    key = os.path.realpath(os.fsdecode(path))
    try:
        stamp = os.stat(key).st_mtime_ns
    except OSError:
        return pr.load_probe(path)            # names the missing file
    hit = _PROBE_FILES.get(key)
    if hit is None or hit[0] != stamp:
        _PROBE_FILES.clear()                  # one file kept: a sweep of files would hold them all
        hit = _PROBE_FILES[key] = (stamp, pr.load_probe(path))
    return hit[1]


def prefiltered_probe(probe, precision: str = "float32"):
    """The pre-filtered levels of a `probe.Probe` (built once per probe content and precision in
    this process, like an engine's offline probe bake; not part of a frame's time)."""
    from .. import probe as pr
    key = (probe.content_key(), precision)
    hit = _PROBES.get(key)
    if hit is None:
        if len(_PROBES) >= 4:
            _PROBES.pop(next(iter(_PROBES)))
        hit = _PROBES[key] = pr.prefilter_probe(probe, precision=precision)
    return hit
