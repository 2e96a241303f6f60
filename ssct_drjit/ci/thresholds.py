"""CI metric thresholds: per scene, filter and roughness bucket, the largest relMSE and HDR-FLIP
the tracer may score at the CI resolution (one TOML file; the repository keeps it at
`REPO_FILE`, tests/thresholds.toml).

The file is written from a measured baseline plus a stated margin by `ssct thresholds update`
(`update`), reviewed by hand and committed; `tests/test_thresholds.py` measures the same cases
(`measure`) on every CI run and fails where a value exceeds its threshold.

What is measured (everything fixed here, so CI and the baseline measure the same thing):
the built-in scene at `CI_RES`, its roughness keys set to the bucket's GGX alpha (scenes
without roughness keys, e.g. `roughness-map`, have one bucket, "scene": their own roughness),
rendered with `pipeline.CI_GBUFFER` and `pipeline.CI_REFERENCE` by `ssct thresholds update` into
the committed inputs (`case_inputs`, tests/data/threshold_inputs.npz: the tests call no Mitsuba), scored by `pipeline.score` with default parameters and the filter, the metrics over
the reference's glossy mask; once per march (`trace.params.MARCHES`, ids of 'hiz' cases
end in '-hiz'), and at one bucket with the probe fallback and with stochastic SSR (`CASE_VARIANTS`,
ids end in '-probe' / '-sssr'; probes at `pipeline.CI_PROBE`), with the edge-aware depth filter
(both filters, '-edge') and with two depth layers ('-layers2', on GBuffers with both layers). threshold = mean + 6 max(sd, pooled relative sd x mean) + 0.003 mean of the
metric over the references of seeds 0..4 (the spread a CI run at another seed may show, plus
float headroom), rounded up to 4 significant digits. The CI run uses seed 0, or $SSCT_CI_REFERENCE_SEED.
The tracer's own outputs are checked much more tightly by `golden`.
"""
from __future__ import annotations

import datetime as _dt
import math
import os
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..base.errors import SSCTError
from ..base.files import read_toml, write_text_atomic
from ..measure.metrics import HEADLINE_METRICS
from ..prefilter.registry import question
from ..trace.sssr import NAME as SSSR

BUCKETS: dict[str, float] = {"sharp": 0.02, "medium": 0.1, "rough": 0.3}   # name -> GGX alpha
SCENE_BUCKET = "scene"            # bucket of scenes without roughness keys (their own roughness)
CI_RES = (32, 24)                 # W, H
METRICS = HEADLINE_METRICS        # the metrics with a threshold per case
MASK = "glossy"
DEFAULT_SIGMAS = 6.0              # threshold = mean + 6 sd + REL_FLOOR mean over the reference seeds
REL_FLOOR = 0.003                 # headroom for float noise where the seeds and targets agree
TARGET_MARGIN = 2.0               # ... at least 2 x the case's largest change across LLVM targets
DEFAULT_SEEDS = (0, 1, 2, 3, 4)   # reference seeds of the baseline
SEED_ENV = "SSCT_CI_REFERENCE_SEED"   # the CI run's reference seed (default: reference_params().seed)
REPO_FILE = Path("tests") / "thresholds.toml"   # where the repository keeps them, relative to its root


def reference_params():
    """The CI references: a quick convergence target (cached on disk per machine)."""
    from ..pipeline import CI_REFERENCE
    return CI_REFERENCE


def ci_seed() -> int:
    """The reference seed of this CI run ($SSCT_CI_REFERENCE_SEED, else the baseline's first)."""
    v = os.environ.get(SEED_ENV)
    try:
        return int(v) if v not in (None, "") else int(reference_params().seed)
    except ValueError:
        raise SSCTError(f"${SEED_ENV}: expected an integer seed, got {v!r}") from None


def gbuffer_settings():
    from ..pipeline import CI_GBUFFER
    return CI_GBUFFER


# the other methods' cases: SSCT with the probe fallback, and stochastic SSR (2 rays, ratio
# resolve, probe), each at the medium bucket (or the scene's own), MIP, the growing march; the
# probe case also on `dome`, whose reflections are all off screen
CASE_VARIANTS = {"ssct": {}, "probe": {"fallback": "probe"},
                 "sssr": {"method": SSSR, "rays": 2, "resolve": "ratio", "fallback": "probe"},
                 "edge": {"depth_filter": "edge"}, "layers2": {"layers": 2}}
BASE_VARIANT = next(iter(CASE_VARIANTS))          # default TraceParams: its case ids carry no suffix
BASELINE_FILTER, CANDIDATE_FILTER = question()      # MIP and the Gaussian (`prefilter.question`)
METHOD_FILTERS = {"edge": (BASELINE_FILTER, CANDIDATE_FILTER)}    # variants cased with both pre-filters (else MIP only)
METHOD_BUCKET = "medium"
PROBE_SCENES = ("dome",)          # scenes with probe cases only


@dataclass(frozen=True)
class Case:
    scene: str
    bucket: str
    roughness: float | None       # None: the scene's own roughness
    filter: str
    march: str = "growing"
    method: str = "ssct"          # a key of CASE_VARIANTS (BASE_VARIANT)

    @property
    def id(self) -> str:
        base = f"{self.scene}-{self.bucket}-{self.filter}"
        base = base if self.march == "growing" else f"{base}-{self.march}"
        return base if self.method == BASE_VARIANT else f"{base}-{self.method}"

    def params(self):
        """The case's TraceParams: defaults, its filter and march, and its method's settings."""
        from ..trace import TraceParams
        return TraceParams(filter=self.filter, march=self.march, **CASE_VARIANTS[self.method])


def cases(scenes=None, filters=None, roughness_values: dict[str, float] | None = None,
          marches=None) -> list[Case]:
    """Every (scene, bucket, filter, march) to threshold; defaults: all built-in scenes, all
    filters, `BUCKETS`, every march (`trace.params.MARCHES`)."""
    from ..prefilter import PREFILTERS
    from ..scenes import BUILTIN, MARCH_SCENES
    from ..trace.params import MARCHES
    every_scene = not scenes
    scenes = list(scenes or MARCH_SCENES)
    filters = list(filters or PREFILTERS)
    buckets = dict(roughness_values or BUCKETS)
    for s in scenes:
        if s not in BUILTIN:
            raise SSCTError(f"scene '{s}': the suite's own thresholds are kept for built-in scenes only "
                            f"({', '.join(BUILTIN)}); for your scenes and implementation: `ssct export`, "
                            "then `ssct thresholds record` and `ssct check`")
    for f in filters:
        if f not in PREFILTERS:
            raise SSCTError(f"filter '{f}': unknown, choose from {', '.join(PREFILTERS)}")
    marches = list(marches or MARCHES)
    for m in marches:
        if m not in MARCHES:
            raise SSCTError(f"march '{m}': unknown, choose from {', '.join(MARCHES)}")
    out = []
    for s in scenes:
        bk = buckets.items() if BUILTIN[s].has_roughness_axis else [(SCENE_BUCKET, None)]
        for b, a in bk:
            for f in filters:
                for m in marches:
                    out.append(Case(s, b, None if a is None else float(a), f, m))
    for s in scenes + ([p for p in PROBE_SCENES if p not in scenes] if every_scene else []):
        bk = [(SCENE_BUCKET, None)] if not BUILTIN[s].has_roughness_axis else [(METHOD_BUCKET, buckets[METHOD_BUCKET])]
        if BASELINE_FILTER not in filters or "growing" not in marches or METHOD_BUCKET not in buckets:
            continue
        for b, a in bk:
            for method in CASE_VARIANTS:
                if method != BASE_VARIANT and (method == "probe" or s not in PROBE_SCENES):
                    for f in METHOD_FILTERS.get(method, (BASELINE_FILTER,)):
                        if f in filters:
                            out.append(Case(s, b, None if a is None else float(a), f, "growing", method))
    return out


def inputs_file() -> Path:
    """The committed inputs the threshold cases score ($SSCT_THRESHOLD_INPUTS, else
    `case_inputs.THRESHOLD_FILE` under the repository root)."""
    from .case_inputs import THRESHOLD_FILE
    env = os.environ.get("SSCT_THRESHOLD_INPUTS")
    return Path(env) if env else Path(__file__).resolve().parents[2] / THRESHOLD_FILE


def case_frame(case: Case, seed: int | None = None, inputs=None):
    """The pipeline.Frame of a case from the committed inputs (`case_inputs.frame`, no Mitsuba):
    its GBuffer (with the second layer for the '-layers2' cases, whose reference is the one-layer
    frame's: the glossy radiance they score is the same), probe, and the reference of seed
    `seed` (default `reference_params().seed`)."""
    from .case_inputs import frame
    return frame(inputs or inputs_file(), case, int(reference_params().seed if seed is None else seed))


def measure_case(case: Case, seed: int | None = None, mode: str = "symbolic", inputs=None) -> dict:
    """Trace one case and score it: {'case', 'result', 'gbuffer', 'reference', 'values', 'rows'}."""
    from ..pipeline import score
    f = case_frame(case, seed, inputs)
    s = score(f, case.params(), metrics=METRICS, masks=(MASK,), warm=0, mode=mode)
    return {"case": case, "result": s.result, "gbuffer": f.gbuffer, "reference": f.reference,
            "rows": s.rows, "base": f.base, "values": {r.metric: r.value for r in s.rows}}


def measure(scenes=None, filters=None, roughness_values=None, progress=None, seeds=(0,),
            inputs=None) -> list[dict]:
    """Tidy rows, one per (scene, bucket, filter, march, metric): the value against the
    reference of each seed in `seeds` (`values`, seed order), their mean and sample standard
    deviation, the first seed's value and noise floor, pixels."""
    rows = []
    todo = cases(scenes, filters, roughness_values)
    from ..pipeline import evaluate_result
    for i, c in enumerate(todo):
        first = measure_case(c, seed=seeds[0], inputs=inputs)     # traced once: one GBuffer for every seed
        per_seed = [first["rows"]] + [
            evaluate_result(case_frame(c, k, inputs), first["result"], METRICS, (MASK,))
            for k in seeds[1:]]
        for j, r in enumerate(first["rows"]):
            vals = [rows[j].value for rows in per_seed]
            rows.append({"scene": c.scene, "bucket": c.bucket, "roughness": c.roughness,
                         "filter": c.filter, "march": c.march, "method": c.method,
                         "metric": r.metric, "mask": r.mask,
                         "value": r.value, "values": vals, "mean": float(np.mean(vals)),
                         "sd": float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
                         "noise_floor": r.noise_floor, "pixels": r.pixels,
                         "hits": int(first["result"].hit.sum()), "traced": int(first["result"].traced.sum())})
        if progress:
            progress(i + 1, len(todo), c)
    return rows


METRIC_MAX = {"flip-hdr": 1.0}    # a metric's largest possible value caps its threshold


def pooled_rel_sd(rows: list[dict]) -> dict[str, float]:
    """Per metric, the median over cases of sd / mean: the typical relative spread over seeds.
    Five seeds estimate one case's sd loosely (it came out 5x too small on one case: a false
    alarm at seed 5), so no case's sd is taken below this."""
    out = {}
    for m in METRICS:
        rel = [r["sd"] / r["mean"] for r in rows if r["metric"] == m and r["mean"] > 0]
        out[m] = float(np.median(rel)) if rel else 0.0
    return out


def threshold_of(mean: float, sd: float, sigmas: float = DEFAULT_SIGMAS, metric: str | None = None,
                 rel_sd_floor: float = 0.0, rel_floor: float = REL_FLOOR) -> float:
    """mean + sigmas max(sd, rel_sd_floor mean) + rel_floor mean: the spread of the metric over
    reference seeds (6 sd: a run checks ~180 values), no smaller than the pooled relative spread
    (`pooled_rel_sd`), plus a relative floor (REL_FLOOR, or TARGET_MARGIN x the case's measured
    change across LLVM targets where larger: `target_changes`),
    rounded up to 4 significant digits, capped at the metric's range (HDR-FLIP <= 1: a cap there
    means the entry guards nothing). (The reference's noise floor is not added: it is a bias
    already inside every seed's value, not a spread; for HDR-FLIP it is ~0.05, far wider than
    the seeds' spread of ~0.001.)"""
    x = min(mean + sigmas * max(sd, rel_sd_floor * abs(mean)) + rel_floor * abs(mean),
            METRIC_MAX.get(metric, math.inf))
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


def render_toml(rows: list[dict], sigmas: float, seeds, res, command: str, version: str, date: str,
                changes: dict | None = None, inputs: dict | None = None) -> str:
    rp = reference_params()
    changes = changes or {}
    pooled = pooled_rel_sd(rows)
    lines = [
        "# CI metric thresholds of the SSCT tracer (tests/test_thresholds.py checks every entry).",
        f"# Written by: {command}",
        f"# Date: {date}; code version: {version}",
        f"# threshold = mean + {sigmas} max(sd, pooled relative sd x mean) + max({REL_FLOOR}, {TARGET_MARGIN} x <metric>_targets)",
        "# mean over the references (<metric>_targets: the largest relative change of the CI value under",
        f"# the other LLVM targets this machine ran: {', '.join(sorted({t for c in changes.values() for t in c.get('_targets', [])})) or 'none'})",
        f"# of seeds {list(seeds)} (pooled relative sd: the median over cases, in [meta]), rounded up",
        "# to 4 significant digits and capped at the metric's range (HDR-FLIP 1.0: such an entry guards",
        "# nothing); <metric>_baseline and <metric>_sd are the mean and spread the CI run is compared with.",
        "# Measured at the resolution and with the GBuffer/reference settings in [meta]; review",
        "# changes by hand before committing (a threshold that grows is a regression to explain).",
        "",
        "[meta]",
        f"res = {_fmt(f'{res[0]}x{res[1]}')}",
        f"gbuffer_spp = {gbuffer_settings().direct_spp}",
        f"mask = {_fmt(MASK)}",
        f"metrics = [{', '.join(_fmt(m) for m in METRICS)}]",
        f"sigmas = {_fmt(float(sigmas))}",
        f"seeds = [{', '.join(str(int(k)) for k in seeds)}]",
        "pooled_rel_sd = { " + ", ".join(f"{_key(m)} = {_fmt(v)}" for m, v in pooled.items()) + " }",
        f"code_version = {_fmt(version)}",
        f"date = {_fmt(date)}",
        "reference = { " + ", ".join(f"{k} = {_fmt(v)}" for k, v in asdict(rp).items()) + " }",
        *(["inputs = { " + ", ".join(f"{k} = {_fmt(v)}" for k, v in inputs.items()) + " }"] if inputs else []),
        "",
    ]
    by_case: dict[tuple, list[dict]] = {}
    for r in rows:
        by_case.setdefault((r["scene"], r["bucket"], r["filter"], r.get("march", "growing"),
                            r.get("method", "ssct")), []).append(r)
    for (scene, bucket, flt, march, method), rs in by_case.items():
        lines += ["[[threshold]]", f"scene = {_fmt(scene)}", f"bucket = {_fmt(bucket)}",
                  f"roughness = {_fmt(rs[0]['roughness'])}", f"filter = {_fmt(flt)}",
                  f"march = {_fmt(march)}"] + ([f"method = {_fmt(method)}"] if method != BASE_VARIANT else [])
        cid = Case(scene, bucket, rs[0]["roughness"], flt, march, method).id
        for r in rs:
            k = _key(r["metric"])
            ch = float(changes.get(cid, {}).get(r["metric"], 0.0))
            floor = max(REL_FLOOR, TARGET_MARGIN * ch)
            lines.append(f"{k} = {_fmt(threshold_of(r['mean'], r['sd'], sigmas, r['metric'], pooled[r['metric']], floor))}"
                         f"    # seeds: {', '.join(f'{v:.5g}' for v in r['values'])}; reference noise "
                         f"{'-' if r['noise_floor'] is None else format(r['noise_floor'], '.3g')}")
            lines.append(f"{k}_baseline = {_fmt(float(r['mean']))}")
            lines.append(f"{k}_sd = {_fmt(float(r['sd']))}")
            lines.append(f"{k}_targets = {_fmt(ch)}")
        lines.append(f"pixels = {rs[0]['pixels']}")
        lines.append("")
    return "\n".join(lines)


def update(path: str | Path, sigmas: float = DEFAULT_SIGMAS, seeds=DEFAULT_SEEDS,
           scenes=None, filters=None, roughness_values=None, res=CI_RES,
           command: str | None = None, progress=None, targets=None, inputs=None,
           render: bool = True) -> Path:
    """Render the cases' inputs (GBuffers, probes, the references of `seeds`) into `inputs`
    (`case_inputs.write`; `render=False` keeps the file there), measure the baseline over
    `seeds` on them and the CI values' change under every other LLVM target (`targets`, default:
    all this CPU runs), and write the thresholds TOML (temporary file, then rename)."""
    from . import case_inputs
    from ..sweeps import code_version
    seeds = [int(k) for k in seeds]
    if not (sigmas >= 0) or len(seeds) < 2 or len(set(seeds)) != len(seeds):
        raise SSCTError(f"--sigmas must be >= 0 and --seeds at least 2 distinct seeds, got {sigmas}, {seeds}")
    path = Path(path)
    inputs = Path(inputs or inputs_file())
    todo = cases(scenes, filters, roughness_values)
    if targets is None:                       # probe them now: a skip is said before any progress
        from ..base import llvm_target
        targets = llvm_target.usable([t for t in llvm_target.available() if t != llvm_target.requested()])
    if render:
        case_inputs.write(inputs, todo, res, seeds, progress, command or "ssct thresholds update")
    case_inputs.check_covers(inputs, todo, res, seeds)
    rows = measure(scenes, filters, roughness_values, progress, seeds=seeds, inputs=inputs)
    changes = target_changes(rows, targets, inputs)
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    in_meta, _ = case_inputs.load(inputs)
    text = render_toml(rows, sigmas, seeds, res, command or "ssct thresholds update", code_version(), date,
                       changes, {"file": inputs.name, "cpu": in_meta["cpu"], "date": in_meta["date"]})
    text += _kept_entries(path, {c.id for c in todo})
    tomllib.loads(text)                       # never write a file we cannot read back
    return write_text_atomic(path, text)


def _kept_entries(path: Path, measured: set[str]) -> str:
    """The [[threshold]] blocks of an existing file whose cases were not measured now (an update
    of some scenes or filters keeps the others' entries as they were)."""
    if not path.is_file():
        return ""
    blocks = path.read_text().split("\n[[threshold]]\n")[1:]
    kept = []
    for b in blocks:
        e = dict(tomllib.loads("[[threshold]]\n" + b)["threshold"][0])
        e["roughness"] = None if e.get("roughness") == "scene" else e.get("roughness")
        if entry_case(e).id not in measured:
            kept.append("[[threshold]]\n" + b.rstrip("\n") + "\n\n")
    return "".join(kept)


def ci_values(case_list, inputs=None) -> dict[str, dict[str, float]]:
    """case id -> metric -> the CI run's value (reference seed `reference_params().seed`)."""
    return {c.id: measure_case(c, inputs=inputs)["values"] for c in case_list}


def target_changes(rows, targets=None, inputs=None) -> dict[str, dict]:
    """case id -> metric -> the largest relative change of the CI value under the other LLVM
    targets (each in a fresh process, `python -m ssct_drjit.ci.thresholds`; a target whose probe fails
    is skipped with its reason, `llvm_target.usable`), against this process's values in `rows`
    (their first seed's); '_targets' lists the targets measured."""
    import json
    import subprocess
    import sys
    import tempfile

    from ..base import llvm_target
    here = llvm_target.requested()
    targets = llvm_target.usable([t for t in (llvm_target.available() if targets is None else targets)
                                  if t != here])
    mine = {}
    for r in rows:
        cid = Case(r["scene"], r["bucket"], r["roughness"], r["filter"], r.get("march", "growing"),
                   r.get("method", "ssct")).id
        mine.setdefault(cid, {})[r["metric"]] = float(r["values"][0])
    out = {cid: {"_targets": targets} for cid in mine}
    for t in targets:
        with tempfile.TemporaryDirectory() as d:
            f = Path(d) / "values.json"
            args = [sys.executable, "-m", "ssct_drjit.ci.thresholds", str(f), str(inputs or inputs_file())]
            env = {**os.environ, "SSCT_LLVM_TARGET": t}
            r = subprocess.run(args + list(mine), env=env, capture_output=True, text=True)
            if r.returncode != 0:
                tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
                raise SSCTError(f"CI values under target {t} failed: {tail[0]}")
            theirs = json.loads(f.read_text())
        for cid, by_metric in mine.items():
            for m, v in by_metric.items():
                rel = abs(theirs[cid][m] - v) / abs(v) if v else 0.0
                out[cid][m] = max(out[cid].get(m, 0.0), rel)
    return out


def load(path: str | Path) -> tuple[dict, list[dict]]:
    """(meta, entries) of a thresholds TOML; entries' roughness is None for the scene's own."""
    from ..trace.params import MARCH_ALIASES, MARCHES
    path = Path(path)
    d = read_toml(path, "no thresholds file (write one with `ssct thresholds update`)")
    entries = []
    for e in d.get("threshold", []):
        missing = [k for k in ("scene", "bucket", "roughness", "filter", *map(_key, METRICS)) if k not in e]
        if missing:
            raise SSCTError(f"{path}: a [[threshold]] entry lacks {', '.join(missing)}: {e}")
        e = dict(e)
        e["roughness"] = None if e["roughness"] == "scene" else float(e["roughness"])
        e["march"] = MARCH_ALIASES.get(e.get("march", "growing"), e.get("march", "growing"))
        if e["march"] not in MARCHES:
            raise SSCTError(f"{path}: a [[threshold]] entry has an unknown march '{e['march']}': {e}")
        e.setdefault("method", "ssct")
        if e["method"] not in CASE_VARIANTS:
            raise SSCTError(f"{path}: a [[threshold]] entry has an unknown method '{e['method']}': {e}")
        entries.append(e)
    return d.get("meta", {}), entries


def entry_case(e: dict) -> Case:
    return Case(e["scene"], e["bucket"], e["roughness"], e["filter"], e.get("march", "growing"),
                e.get("method", "ssct"))


if __name__ == "__main__":     # python -m ssct_drjit.ci.thresholds OUT.json INPUTS.npz CASE_ID ...: this target's CI values
    import json
    import sys
    from ..base.variant import use_variant
    use_variant()
    ids = set(sys.argv[3:])
    Path(sys.argv[1]).write_text(json.dumps(ci_values([c for c in cases() if c.id in ids], sys.argv[2])))
