"""Sweep configs for the tests: `sweep_toml(...)` gives a sweep config's TOML text,
`write_sweep(folder, ...)` writes it and gives its path. The defaults are the minimal valid config
(`version = 1`, a [grid] of one scene and one filter: `GRID`), so a test states only what it is
about:

    write_sweep(tmp_path, grid={"res": ["16x12"]}, quality={"layers": [1, 2]})
    write_sweep(tmp_path, name="b", masks=["glossy"], filename="sweep.toml")

- `grid` is merged over `GRID`: a key set to None leaves it out (`grid={"scenes": None}`), and
  `frames` replaces the default `scenes` (as it does in a config) unless `scenes` is given too;
  `grid=None` writes no [grid] at all.
- `quality`, `gbuffer`, `reference`, `probe`, `path`: their sections, left out when None; a key set
  to None is left out.
- `**top`: the top-level keys (`name`, `metrics`, `masks`, or a misspelt one); a dict among them is
  written as a section of its own (e.g. `gridd={...}`). `version=None` leaves `version` out.

The format: ssct_drjit/sweeps/config.py (`load_config`), docs/sweep-keys.md. The TOML writer
knows what configs hold: str, int, float, bool, lists of them and inline tables
(`frames = [{scene = "spheres", roughness = 0.1}]`). A defect the builder cannot write (TOML that
does not parse) stays a literal string in its test."""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

GRID = MappingProxyType({"scenes": ["spheres"], "filters": ["mip"]})
SECTIONS = ("grid", "quality", "gbuffer", "reference", "probe", "path")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_NO_GRID_OVERRIDE = MappingProxyType({})


def _string(s: str) -> str:
    """A TOML basic string."""
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    if not isinstance(k, str):
        raise TypeError(f"TOML keys are strings, got {k!r}")
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def toml_value(v) -> str:
    """`v` as a TOML value: str, int, float, bool, a list (or tuple) of values, a dict as an
    inline table."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)                 # '0.1', '1e-05', '1e+16': all TOML floats
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML value for {v!r} ({type(v).__name__})")


def _section(name: str, keys: Mapping) -> list[str]:
    return [f"[{_key(name)}]"] + [f"{_key(k)} = {toml_value(v)}" for k, v in keys.items() if v is not None]


def sweep_toml(*, version: int | None = 1, grid: Mapping | None = _NO_GRID_OVERRIDE,
               quality: Mapping | None = None, gbuffer: Mapping | None = None,
               reference: Mapping | None = None, probe: Mapping | None = None,
               path: Mapping | None = None, **top) -> str:
    """A sweep config's TOML text: the minimal valid config with what is given (module docstring)."""
    if grid is not None:
        base = dict(GRID)
        if grid.get("frames") is not None:
            del base["scenes"]
        grid = {**base, **grid}
    sections = dict(zip(SECTIONS, (grid, quality, gbuffer, reference, probe, path)))
    scalars = {"version": version, **{k: v for k, v in top.items() if not isinstance(v, Mapping)}}
    sections.update({k: v for k, v in top.items() if isinstance(v, Mapping)})
    lines = [f"{_key(k)} = {toml_value(v)}" for k, v in scalars.items() if v is not None]
    for name, keys in sections.items():
        if keys is not None:
            lines += _section(name, keys)
    return "\n".join(lines) + "\n"


def write_sweep(folder: Path, /, *, filename: str = "s.toml", **config) -> Path:
    """Write `sweep_toml(**config)` to folder/filename (its top-level `name` key is `name=`)."""
    p = Path(folder) / filename
    p.write_text(sweep_toml(**config))
    return p
