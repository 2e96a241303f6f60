"""The tracing methods by name (TraceParams.method). A method is a module with
`lanes(params) -> int` (adjacent lanes per traced pixel: `KernelShape.rays`),
`prepare(idx, params, T) -> (lanes, extra)`, `kernel(frame, screen, opaque, shape, extra,
mark=None, key="")` (per lane), its frozen twin `frozen`, and `finish(out, idx, lanes, extra,
f, screen, T, params, mode)` (per-lane outputs -> per-pixel ones). Adding a method is adding
its file and an entry here (and its name to params.METHODS)."""
from __future__ import annotations

from . import sssr, ssct, ssct_bilateral, ssct_coverage, ssct_subcones
from .params import METHODS as METHOD_NAMES

METHODS = {"ssct": ssct, "sssr": sssr, "ssct-bilateral": ssct_bilateral,
           "ssct-subcones": ssct_subcones, "ssct-coverage": ssct_coverage}
assert tuple(METHODS) == METHOD_NAMES
