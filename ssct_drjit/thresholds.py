"""CI metric thresholds: per scene, filter and roughness bucket, the largest relMSE and HDR-FLIP
the tracer may score at the CI resolution (`tests/thresholds.toml`).

The file is written from a measured baseline plus a stated margin by `ssct thresholds update`
(`update`), reviewed by hand and committed; `tests/test_thresholds.py` measures the same cases
(`measure`) on every CI run and fails where a value exceeds its threshold.

What is measured (everything fixed here, so CI and the baseline measure the same thing):
the built-in scene at `CI_RES`, its roughness keys set to the bucket's GGX alpha (scenes
without roughness keys, e.g. `roughness-map`, have one bucket, "scene": their own roughness),
the GBuffer with `GBUFFER_SPP` samples (seed 0), the reference of `REFERENCE_PARAMS` (cached on
disk by `reference.get_reference`), `trace.trace` with default parameters and the filter, and
the metrics over the reference's glossy mask; once per march (`MARCHES`, ids of 'hiz' cases
end in '-hiz'). threshold = value (1 + margin) + abs_margin,
rounded up to 4 significant digits.
"""
from __future__ import annotations

import datetime as _dt
import math
import os
import sys
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import SSCTError
from .files import read_toml, write_text_atomic

BUCKETS: dict[str, float] = {"sharp": 0.02, "medium": 0.1, "rough": 0.3}   # name -> GGX alpha
SCENE_BUCKET = "scene"            # bucket of scenes without roughness keys (their own roughness)
CI_RES = (32, 24)                 # W, H
GBUFFER_SPP = 16                  # direct and albedo samples of the GBuffer
METRICS = ("relmse", "flip-hdr")
MASK = "glossy"
DEFAULT_MARGIN = 0.10             # relative headroom over the baseline
DEFAULT_ABS_MARGIN = 0.005        # absolute headroom (both metrics are O(0.01 .. 1))
DEFAULT_PATH = Path(__file__).resolve().parents[1] / "tests" / "thresholds.toml"


def reference_params():
    """The CI references: a quick convergence target (they are cached per test session)."""
    from .reference import ReferenceParams
    return ReferenceParams(target_rel_error=0.05, spp_max=512, spp_batch=32, min_batches=4,
                           seed=0, full_spp=0)


MARCHES = ("seed", "hiz")         # TraceParams.march values with thresholds


@dataclass(frozen=True)
class Case:
    scene: str
    bucket: str
    roughness: float | None       # None: the scene's own roughness
    filter: str
    march: str = "seed"

    @property
    def id(self) -> str:
        base = f"{self.scene}-{self.bucket}-{self.filter}"
        return base if self.march == "seed" else f"{base}-{self.march}"


def cases(scenes=None, filters=None, roughness_values: dict[str, float] | None = None,
          marches=None) -> list[Case]:
    """Every (scene, bucket, filter, march) to threshold; defaults: all built-in scenes, all
    filters, `BUCKETS`, `MARCHES`."""
    from .prefilter import PREFILTERS
    from .scenes import BUILTIN
    scenes = list(scenes or BUILTIN)
    filters = list(filters or PREFILTERS)
    buckets = dict(roughness_values or BUCKETS)
    for s in scenes:
        if s not in BUILTIN:
            raise SSCTError(f"scene '{s}': thresholds are kept for built-in scenes only "
                            f"({', '.join(BUILTIN)})")
    for f in filters:
        if f not in PREFILTERS:
            raise SSCTError(f"filter '{f}': unknown, choose from {', '.join(PREFILTERS)}")
    marches = list(marches or MARCHES)
    for m in marches:
        if m not in MARCHES:
            raise SSCTError(f"march '{m}': unknown, choose from {', '.join(MARCHES)}")
    out = []
    for s in scenes:
        bk = buckets.items() if BUILTIN[s].roughness_keys else [(SCENE_BUCKET, None)]
        for b, a in bk:
            for f in filters:
                for m in marches:
                    out.append(Case(s, b, None if a is None else float(a), f, m))
    return out


_INPUTS: dict[tuple, tuple] = {}     # (scene, roughness, res) -> (gbuffer, reference), per process


def case_inputs(scene: str, roughness: float | None, res=CI_RES, cache_dir=None):
    """(GBuffer, reference) of one scene and roughness, made once per process (the reference
    also lives in the on-disk cache)."""
    key = (scene, roughness, tuple(res))
    if key not in _INPUTS:
        from .gbuffer import render_gbuffer
        from .reference import get_reference
        from .scenes import load_scene
        loaded = load_scene(scene, roughness=roughness)
        g = render_gbuffer(loaded, *res, direct_spp=GBUFFER_SPP, albedo_spp=GBUFFER_SPP, seed=0)
        ref, _ = get_reference(loaded, g, reference_params(), cache_dir=cache_dir)
        _INPUTS[key] = (g, ref)
    return _INPUTS[key]


def measure_case(case: Case, res=CI_RES, cache_dir=None) -> dict:
    """Trace one case and score it: {'case', 'result', 'gbuffer', 'reference', 'values', 'rows'}."""
    from .metrics import metric
    from .trace import TraceParams, trace
    g, ref = case_inputs(case.scene, case.roughness, res, cache_dir)
    result = trace(g, TraceParams(filter=case.filter, march=case.march))
    from .trace import composite_base
    base = composite_base(g)     # FLIP judges the composite (emission + direct + reflection)
    rows = [metric(m, result.reflection, ref.radiance, ref.glossy, MASK, variance=ref.variance,
                   base=base) for m in METRICS]
    return {"case": case, "result": result, "gbuffer": g, "reference": ref, "rows": rows, "base": base,
            "values": {r.metric: r.value for r in rows}}


def measure(scenes=None, filters=None, roughness_values=None, res=CI_RES, cache_dir=None,
            progress=None) -> list[dict]:
    """Tidy rows, one per (scene, bucket, filter, metric): value, noise floor, pixels."""
    rows = []
    todo = cases(scenes, filters, roughness_values)
    for i, c in enumerate(todo):
        m = measure_case(c, res, cache_dir)
        for r in m["rows"]:
            rows.append({"scene": c.scene, "bucket": c.bucket, "roughness": c.roughness,
                         "filter": c.filter, "march": c.march, "metric": r.metric, "mask": r.mask, "value": r.value,
                         "noise_floor": r.noise_floor, "pixels": r.pixels,
                         "hits": int(m["result"].hit.sum()), "traced": int(m["result"].traced.sum())})
        if progress:
            progress(i + 1, len(todo), c)
    return rows


METRIC_MAX = {"flip-hdr": 1.0}    # a metric's largest possible value caps its threshold


def threshold_of(value: float, margin: float, abs_margin: float, metric: str | None = None) -> float:
    """value (1 + margin) + abs_margin, rounded up to 4 significant digits, capped at the
    metric's range (HDR-FLIP <= 1: a cap there means the entry guards nothing)."""
    x = min(value * (1.0 + margin) + abs_margin, METRIC_MAX.get(metric, math.inf))
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(x)) - 3
    return math.ceil(x / 10.0 ** e) * 10.0 ** e


def _key(metric: str) -> str:
    return metric.replace("-", "_")


def _fmt(x) -> str:
    if x is None:
        return '"scene"'
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return f"{x:.6g}" if ("e" in f"{x:.6g}" or "." in f"{x:.6g}") else f"{x:.6g}.0"


def render_toml(rows: list[dict], margin: float, abs_margin: float, res, command: str,
                version: str, date: str) -> str:
    rp = reference_params()
    lines = [
        "# CI metric thresholds of the SSCT tracer (tests/test_thresholds.py checks every entry).",
        f"# Written by: {command}",
        f"# Date: {date}; code version: {version}",
        f"# Margin: threshold = measured * (1 + {margin}) + {abs_margin}, rounded up to 4 significant digits",
        "# and capped at the metric's range (HDR-FLIP 1.0: such an entry guards nothing).",
        "# Measured at the resolution and with the GBuffer/reference settings in [meta]; review",
        "# changes by hand before committing (a threshold that grows is a regression to explain).",
        "",
        "[meta]",
        f"res = {_fmt(f'{res[0]}x{res[1]}')}",
        f"gbuffer_spp = {GBUFFER_SPP}",
        f"mask = {_fmt(MASK)}",
        f"metrics = [{', '.join(_fmt(m) for m in METRICS)}]",
        f"margin = {_fmt(float(margin))}",
        f"abs_margin = {_fmt(float(abs_margin))}",
        f"code_version = {_fmt(version)}",
        f"date = {_fmt(date)}",
        "reference = { " + ", ".join(f"{k} = {_fmt(v)}" for k, v in asdict(rp).items()) + " }",
        "",
    ]
    by_case: dict[tuple, list[dict]] = {}
    for r in rows:
        by_case.setdefault((r["scene"], r["bucket"], r["filter"], r.get("march", "seed")), []).append(r)
    for (scene, bucket, flt, march), rs in by_case.items():
        lines += ["[[threshold]]", f"scene = {_fmt(scene)}", f"bucket = {_fmt(bucket)}",
                  f"roughness = {_fmt(rs[0]['roughness'])}", f"filter = {_fmt(flt)}",
                  f"march = {_fmt(march)}"]
        for r in rs:
            lines.append(f"{_key(r['metric'])} = {_fmt(threshold_of(r['value'], margin, abs_margin, r['metric']))}"
                         f"    # measured {r['value']:.5g}, reference noise "
                         f"{'-' if r['noise_floor'] is None else format(r['noise_floor'], '.3g')}")
        lines.append(f"pixels = {rs[0]['pixels']}")
        lines.append("")
    return "\n".join(lines)


def update(path: str | Path = DEFAULT_PATH, margin: float = DEFAULT_MARGIN,
           abs_margin: float = DEFAULT_ABS_MARGIN, scenes=None, filters=None, roughness_values=None,
           res=CI_RES, cache_dir=None, command: str | None = None, progress=None) -> Path:
    """Measure the baseline and write the thresholds TOML (temporary file, then rename)."""
    from .sweep import code_version
    if not (margin >= 0 and abs_margin >= 0):
        raise SSCTError(f"--margin/--abs-margin must be >= 0, got {margin}, {abs_margin}")
    path = Path(path)
    rows = measure(scenes, filters, roughness_values, res, cache_dir, progress)
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    text = render_toml(rows, margin, abs_margin, res, command or "ssct thresholds update",
                       code_version(), date)
    tomllib.loads(text)                       # never write a file we cannot read back
    return write_text_atomic(path, text)


def load(path: str | Path = DEFAULT_PATH) -> tuple[dict, list[dict]]:
    """(meta, entries) of a thresholds TOML; entries' roughness is None for the scene's own."""
    path = Path(path)
    d = read_toml(path, "no thresholds file (write one with `ssct thresholds update`)")
    entries = []
    for e in d.get("threshold", []):
        missing = [k for k in ("scene", "bucket", "roughness", "filter", *map(_key, METRICS)) if k not in e]
        if missing:
            raise SSCTError(f"{path}: a [[threshold]] entry lacks {', '.join(missing)}: {e}")
        e = dict(e)
        e["roughness"] = None if e["roughness"] == "scene" else float(e["roughness"])
        e.setdefault("march", "seed")
        if e["march"] not in MARCHES:
            raise SSCTError(f"{path}: a [[threshold]] entry has an unknown march '{e['march']}': {e}")
        entries.append(e)
    return d.get("meta", {}), entries


def entry_case(e: dict) -> Case:
    return Case(e["scene"], e["bucket"], e["roughness"], e["filter"], e.get("march", "seed"))


# --------------------------------------------------------------------------- CLI


def cmd_update(args) -> int:
    from .variant import use_variant
    use_variant(getattr(args, "variant", None))
    command = (f"ssct thresholds update --margin {args.margin} --abs-margin {args.abs_margin} "
               f"--res {args.res[0]}x{args.res[1]}"
               + "".join(f" --scene {s}" for s in args.scene or [])
               + "".join(f" --filter {f}" for f in args.filter or []))

    def progress(i, n, c):
        if not os.environ.get("CI"):
            print(f"  [{i}/{n}] {c.id}", file=sys.stderr)
    path = update(args.output, margin=args.margin, abs_margin=args.abs_margin,
                  scenes=args.scene or None, filters=args.filter or None, res=args.res,
                  cache_dir=args.cache_dir, command=command, progress=progress)
    _, entries = load(path)
    print(f"wrote {path} ({len(entries)} thresholds); review it before committing")
    return 0


def add_commands(sub) -> None:
    """Register `thresholds update` on an argparse subparsers object."""
    from .cli import _res
    th = sub.add_parser("thresholds", help="CI metric thresholds (tests/thresholds.toml)")
    ths = th.add_subparsers(dest="thresholds_command", required=True, metavar="ACTION")
    up = ths.add_parser("update", help="measure the baseline and write the thresholds TOML")
    up.add_argument("-o", "--output", default=str(DEFAULT_PATH), help=f"TOML path ({DEFAULT_PATH.name} in tests/)")
    up.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                    help=f"relative headroom over the measured value ({DEFAULT_MARGIN})")
    up.add_argument("--abs-margin", type=float, default=DEFAULT_ABS_MARGIN,
                    help=f"absolute headroom ({DEFAULT_ABS_MARGIN})")
    up.add_argument("--scene", action="append", help="built-in scene (repeatable; default: all)")
    up.add_argument("--filter", action="append", help="pre-filter (repeatable; default: all)")
    up.add_argument("--res", type=_res, default=CI_RES, metavar="WxH",
                    help=f"resolution ({CI_RES[0]}x{CI_RES[1]}; the CI test uses this)")
    up.add_argument("--cache-dir", default=None, help="reference cache folder")
    up.set_defaults(func=cmd_update)
