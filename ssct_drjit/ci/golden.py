"""Golden outputs: the tracer's own outputs per CI case, stored compactly in one file (the
repository keeps it at `REPO_FILE`, tests/golden.npz) and compared on every CI run. SSCT is deterministic, so any behavioural
change to the tracer shows up here, named per case, long before an error metric moves.

A case is a `thresholds.Case` (built-in scene, roughness bucket, filter, march), traced with
default `TraceParams` on its committed inputs (`case_inputs`, tests/data/golden_inputs.npz: the
GBuffer of `pipeline.CI_GBUFFER` at `GOLDEN_RES`, its second layer and probe where the case
uses them), so the outputs depend on the tracer alone. Stored per case: reflection (HxWx3 float32),
confidence, hit_u, hit_v (float32) and steps (uint16).

Comparison (`compare`): a pixel is *matched* when it is traced in both, hits in both or misses
in both, its hit moved by at most `HIT_PX` and its step count is equal; other traced pixels are
*flipped* (float noise can flip a near-tangent crossing). Per case, three robust quantities are
compared with the case's allowance: the flipped pixels, the matched pixels whose reflection or
confidence changed by more than each of `LEVELS` (relative), and the frame's mean reflection
ratio. The allowances (`measure_tolerance`) are MARGIN x the largest of each quantity measured
between Dr.Jit's loop modes, thread counts and LLVM targets (instruction sets and vector
widths: `llvm_target`), plus floors; they are stored with the outputs, per case.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import SSCTError

GOLDEN_RES = (64, 48)                   # W, H
HIT_PX = 0.25                           # a hit that moves further than this (pixels) is a flip
CHANNELS = ("reflection", "confidence", "hit_u", "hit_v", "steps")
LEVELS = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1)  # relative changes counted per case (1e-5: ~170 float32 ulps)
MARGIN = 2.0                            # allowance = MARGIN x the largest measured count, plus the floors
PX_FLOOR = 1                            # pixels per level and case beyond the measured ones
FLIP_FLOOR = 2                          # flipped pixels per case beyond the measured ones
RATIO_FLOOR = 1e-5                      # |mean reflection ratio - 1| always allowed
ATOL = 1e-6                             # radiance units; the scenes' reflections are O(0.01 .. 1)
REPO_FILE = Path("tests") / "golden.npz"   # where the repository keeps them, relative to its root


def cases():
    from .thresholds import cases as th_cases
    return th_cases()


def inputs_file() -> Path:
    """The committed inputs the golden cases trace ($SSCT_GOLDEN_INPUTS, else `case_inputs.GOLDEN_FILE`
    under the repository root)."""
    from .case_inputs import GOLDEN_FILE
    env = os.environ.get("SSCT_GOLDEN_INPUTS")
    return Path(env) if env else Path(__file__).resolve().parents[2] / GOLDEN_FILE


def case_frame(case, inputs=None):
    """The frame a case traces, from the committed inputs (`case_inputs.frame`: no Mitsuba)."""
    from .case_inputs import frame
    return frame(inputs or inputs_file(), case)


def trace_case(case, mode: str = "symbolic", inputs=None) -> dict[str, np.ndarray]:
    """The stored outputs of one case, traced on its committed inputs."""
    from ..trace import trace
    f = case_frame(case, inputs)
    r = trace(f.gbuffer, case.params(), mode=mode, probe=f.probe)
    return {"reflection": r.reflection.astype(np.float32), "confidence": r.confidence.astype(np.float32),
            "hit_u": r.hit_u.astype(np.float32), "hit_v": r.hit_v.astype(np.float32),
            "steps": np.minimum(r.steps, 65535).astype(np.uint16)}


@dataclass
class Diff:
    """How one case's outputs differ from its golden ones."""
    case: str
    traced: int                   # pixels traced in either
    flipped: int                  # hit status, position (> HIT_PX) or step count changed
    over: int                     # matched pixels beyond the finest level, LEVELS[0]
    max_rel: float                # largest |a - b| / max(|a|, |b|, atol) over matched pixels
    mean_ratio: float             # sum(new reflection) / sum(golden reflection) over matched pixels
    max_flips: int
    ok: bool
    over_by_level: tuple = ()     # matched pixels beyond each of LEVELS
    allowed_over: tuple = ()      # the case's allowance per level
    ratio_tol: float = 0.0        # allowed |mean_ratio - 1|

    def line(self) -> str:
        state = "ok" if self.ok else "CHANGED"
        worst = [f"{n} > {lv:g} (allowed {a})" for lv, n, a in zip(LEVELS, self.over_by_level, self.allowed_over)
                 if n > a] or [f"{self.over} > {LEVELS[0]:g}"]
        return (f"{self.case}: {state}: of {self.traced} traced px {', '.join(worst)} "
                f"(max rel {self.max_rel:.3g}), {self.flipped} flipped (allowed {self.max_flips}), "
                f"reflection x{self.mean_ratio:.5f} (allowed +-{self.ratio_tol:.2g})")


def _stats(new: dict, old: dict):
    traced = (old["steps"] > 0) | (new["steps"] > 0)
    hit_o, hit_n = old["confidence"] > 0, new["confidence"] > 0
    moved = (np.abs(new["hit_u"] - old["hit_u"]) > HIT_PX) | (np.abs(new["hit_v"] - old["hit_v"]) > HIT_PX)
    flipped = traced & ((hit_o != hit_n) | (moved & hit_o & hit_n) | (new["steps"] != old["steps"]))
    matched = traced & ~flipped
    a, b = new["reflection"].astype(np.float64), old["reflection"].astype(np.float64)
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), ATOL)
    rel = (np.abs(a - b) / scale).max(-1)
    ca, cb = new["confidence"].astype(np.float64), old["confidence"].astype(np.float64)
    rel = np.maximum(rel, np.abs(ca - cb) / np.maximum(np.maximum(ca, cb), ATOL))
    absd = np.maximum(np.abs(a - b).max(-1), np.abs(ca - cb))
    sa, sb = a[matched].sum(), b[matched].sum()
    return traced, flipped, matched, rel, absd, (sa / sb if sb > 0 else (1.0 if sa == 0 else np.inf))


def counts(new: dict, old: dict) -> dict:
    """The compared quantities of one case: flipped pixels, matched pixels beyond each of
    LEVELS (relative, and more than ATOL apart), |mean ratio - 1| and the largest relative change."""
    traced, flipped, matched, rel, absd, ratio = _stats(new, old)
    beyond = matched & (absd > ATOL)
    return {"traced": int(traced.sum()), "flips": int(flipped.sum()),
            "over": [int((beyond & (rel > lv)).sum()) for lv in LEVELS],
            "ratio": float(abs(ratio - 1.0)) if np.isfinite(ratio) else float("inf"), "mean_ratio": float(ratio),
            "max_rel": float(rel[matched].max()) if matched.any() else 0.0}


def allowance(measured: list[dict]) -> dict:
    """A case's tolerance from its counts under every measured target and mode: MARGIN x the
    largest, plus the floors."""
    worst = lambda f: max((m[f] for m in measured), default=0)  # noqa: E731
    over = [max((m["over"][i] for m in measured), default=0) for i in range(len(LEVELS))]
    return {"flips": int(math.ceil(MARGIN * worst("flips"))) + FLIP_FLOOR,
            "over": [int(math.ceil(MARGIN * n)) + PX_FLOOR for n in over],
            "ratio": max(RATIO_FLOOR, MARGIN * worst("ratio"))}


def compare(case_id: str, new: dict, old: dict, tol: dict) -> Diff:
    """`new` against the golden `old` within the case's measured allowance (`tol['cases']`;
    the floors alone for a case that has none)."""
    if new["reflection"].shape != old["reflection"].shape:
        return Diff(case_id, int(new["reflection"].shape[0] * new["reflection"].shape[1]), -1, -1,
                    float("inf"), float("nan"), 0, False)
    allow = tol.get("cases", {}).get(case_id) or allowance([])
    c = counts(new, old)
    ratio = c["mean_ratio"]
    ok = (c["flips"] <= allow["flips"] and all(n <= a for n, a in zip(c["over"], allow["over"]))
          and c["ratio"] <= allow["ratio"])
    return Diff(case_id, c["traced"], c["flips"], c["over"][0], c["max_rel"], float(ratio), allow["flips"],
                ok, tuple(c["over"]), tuple(allow["over"]), allow["ratio"])


def _target_outputs(target: str, case_list, inputs) -> dict[str, dict]:
    """The outputs of every case traced in a fresh process compiling for `target`."""
    import subprocess
    import sys
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "outputs.npz"
        env = {**os.environ, "SSCT_LLVM_TARGET": target}
        r = subprocess.run([sys.executable, "-m", "ssct_drjit.ci.golden", str(out), str(inputs),
                            *[c.id for c in case_list]], env=env, capture_output=True, text=True)
        if r.returncode != 0:
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
            raise SSCTError(f"golden outputs under target {target} failed: {tail[0]}")
        return load(out)[1]


def measure_tolerance(case_list=None, inputs=None, progress=None,
                      targets=None) -> tuple[dict, dict[str, dict]]:
    """Trace every case symbolic (all threads: the stored outputs), evaluated, with one Dr.Jit
    thread, and in fresh processes under every other LLVM target this CPU runs
    (`llvm_target.usable()`: a target whose probe fails to compile or aborts is skipped, its
    reason printed and kept in the tolerance's 'skipped_targets'); each case's allowance is
    MARGIN x its largest difference from the stored outputs, plus floors. Returns (tolerance,
    the stored outputs by case id)."""
    import drjit as dr
    from ..base import llvm_target
    case_list = list(case_list or cases())
    inputs = Path(inputs or inputs_file())
    here = llvm_target.requested()
    skipped: dict[str, str] = {}
    targets = llvm_target.usable([t for t in (llvm_target.available() if targets is None else targets)
                                  if t != here], skipped=skipped)
    n0 = dr.thread_count()
    outputs, per_case = {}, {c.id: {} for c in case_list}
    for i, c in enumerate(case_list):
        base = outputs[c.id] = trace_case(c, "symbolic", inputs)
        per_case[c.id]["evaluated"] = counts(trace_case(c, "evaluated", inputs), base)
        dr.set_thread_count(1)
        try:
            per_case[c.id]["1 thread"] = counts(trace_case(c, "symbolic", inputs), base)
        finally:
            dr.set_thread_count(n0)
        if progress:
            progress(i + 1, len(case_list) + len(targets), c)
    for j, t in enumerate(targets):
        other = _target_outputs(t, case_list, inputs)
        for c in case_list:
            per_case[c.id][f"target {t}"] = counts(other[c.id], outputs[c.id])
        if progress:
            progress(len(case_list) + j + 1, len(case_list) + len(targets), f"target {t}")
    summary = {}
    for cid, by_source in per_case.items():
        for src, m in by_source.items():
            s = summary.setdefault(src, {"max_rel": 0.0, "max_flips": 0, "max_over": [0] * len(LEVELS),
                                         "max_ratio": 0.0, "cases_differing": 0})
            s["max_rel"], s["max_flips"] = max(s["max_rel"], m["max_rel"]), max(s["max_flips"], m["flips"])
            s["max_over"] = [max(a, b) for a, b in zip(s["max_over"], m["over"])]
            s["max_ratio"] = max(s["max_ratio"], m["ratio"])
            s["cases_differing"] += int(m["flips"] > 0 or m["over"][0] > 0)
    tol = {"levels": list(LEVELS), "margin": MARGIN, "px_floor": PX_FLOOR, "flip_floor": FLIP_FLOOR,
           "ratio_floor": RATIO_FLOOR, "hit_px": HIT_PX, "atol": ATOL, "base_target": llvm_target.describe(),
           "sources": sorted(summary), "measured": summary, "skipped_targets": skipped,
           "cases": {cid: allowance(list(by.values())) for cid, by in per_case.items()}}
    return tol, outputs


def merge_measured(old: dict, new: dict) -> dict:
    """The per-source summary of two sets of cases (`measure_tolerance`'s "measured"): maxima of
    the maxima, sums of `cases_differing` (exact when the sets are disjoint, an upper bound
    where a re-measured case was in both)."""
    out = {}
    for src in sorted(set(old) | set(new)):
        a, b = old.get(src), new.get(src)
        if a is None or b is None:
            out[src] = dict(a or b)
            continue
        out[src] = {"max_rel": max(a["max_rel"], b["max_rel"]), "max_flips": max(a["max_flips"], b["max_flips"]),
                    "max_over": [max(x, y) for x, y in zip(a["max_over"], b["max_over"])],
                    "max_ratio": max(a["max_ratio"], b["max_ratio"]),
                    "cases_differing": a["cases_differing"] + b["cases_differing"]}
    return out


def save(path, outputs: dict[str, dict], meta: dict) -> Path:
    """One compressed .npz (case/channel arrays + a JSON 'meta'), written to a temporary name
    and renamed."""
    from ..base.files import write_npz_atomic
    return write_npz_atomic(path, {f"{cid}/{k}": v for cid, o in outputs.items() for k, v in o.items()}, meta)


def load(path) -> tuple[dict, dict[str, dict]]:
    """(meta, {case id: {channel: array}})."""
    path = Path(path)
    if not path.is_file():
        raise SSCTError(f"{path}: no golden outputs (write them with `ssct thresholds update`)")
    try:
        z = np.load(path)
    except (OSError, ValueError) as e:
        raise SSCTError(f"{path}: not a golden-output file ({e})") from None
    meta = json.loads(bytes(z["meta"]).decode())
    out: dict[str, dict] = {}
    for k in z.files:
        if k == "meta":
            continue
        cid, _, ch = k.rpartition("/")
        out.setdefault(cid, {})[ch] = z[k]
    for cid, o in out.items():
        missing = [c for c in CHANNELS if c not in o]
        if missing:
            raise SSCTError(f"{path}: case {cid} lacks channels {', '.join(missing)}")
    return meta, out


def update(path, res=GOLDEN_RES, case_list=None, progress=None, inputs=None,
           render: bool = True, command: str = "") -> tuple[Path, list[Diff]]:
    """Render the cases' inputs into `inputs` (`case_inputs.write`; `render=False` keeps the
    file there), measure the tolerance on them, trace every case, write the outputs; returns the
    diffs against the previous file (empty when there was none) so the caller can say what
    changed."""
    from . import case_inputs
    from ..sweeps import code_version
    case_list = list(case_list or cases())
    inputs = Path(inputs or inputs_file())
    if render:
        case_inputs.write(inputs, case_list, res, progress=progress, command=command)
    case_inputs.check_covers(inputs, case_list, res)
    tol, outputs = measure_tolerance(case_list, inputs, progress)
    old = {}
    if Path(path).is_file():
        try:
            old_meta, old = load(path)
        except SSCTError:
            old_meta = {}
        if old_meta.get("res") != f"{res[0]}x{res[1]}":
            old = {}                      # another resolution: nothing to compare or keep
    diffs = [compare(cid, o, old[cid], tol) for cid, o in outputs.items() if cid in old]
    # cases not re-measured (e.g. `--scene` given) keep their golden outputs and allowances
    kept = [cid for cid in old if cid not in outputs]
    outputs = {**{cid: old[cid] for cid in kept}, **outputs}
    old_tol = old_meta.get("tolerance", {}) if old else {}
    old_cases = old_tol.get("cases", {})
    tol["cases"] = {**{cid: old_cases[cid] for cid in kept if cid in old_cases}, **tol["cases"]}
    if kept:
        tol["measured"] = merge_measured(old_tol.get("measured", {}), tol["measured"])
        tol["sources"] = sorted(tol["measured"])
    from ..trace import TraceParams
    in_meta, _ = case_inputs.load(inputs)
    meta = {"res": f"{res[0]}x{res[1]}", "tolerance": tol, "code_version": code_version(),
            "inputs": {"file": inputs.name, "date": in_meta["date"], "cpu": in_meta["cpu"]},
            "params": TraceParams().to_dict(),
            "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "variant": _variant(), "cases": list(outputs)}
    return save(path, outputs, meta), diffs


def changed_defaults(meta: dict) -> list[str]:
    """'name: recorded -> now' for every TraceParams default that differs from the one the
    golden outputs were recorded with (a changed default is a behaviour change for every user,
    even where no CI case exercises it, e.g. max_steps above the steps any case takes)."""
    from ..trace import TraceParams
    now, rec = TraceParams().to_dict(), meta.get("params", {})
    return [f"{k}: {rec.get(k, '(absent)')!r} -> {now.get(k, '(absent)')!r}"
            for k in sorted(set(now) | set(rec)) if rec.get(k, None) != now.get(k, None)
            or (k in now) != (k in rec)]


def _variant() -> str:
    from ..base.variant import active_variant
    return active_variant() or ""


def write_artifacts(out_dir, new: dict, old: dict) -> list[Path]:
    """EXRs of the new and golden reflection and their difference, and the flipped pixels."""
    from ..base.exr import write_exr
    out = Path(out_dir)
    rgb = lambda a: {c: a[..., i].astype(np.float32) for i, c in enumerate("RGB")}  # noqa: E731
    traced, flipped, *_ = _stats(new, old)
    return [write_exr(out / "golden_new.exr", {**rgb(new["reflection"]), "confidence": new["confidence"]}),
            write_exr(out / "golden_old.exr", {**rgb(old["reflection"]), "confidence": old["confidence"]}),
            write_exr(out / "golden_diff.exr", {**rgb(new["reflection"] - old["reflection"]),
                                                "flipped": flipped.astype(np.float32)})]


def dump(path, inputs, case_list=None, mode: str = "symbolic") -> Path:
    """Trace every case on `inputs` in this process (its $SSCT_LLVM_TARGET) and save the outputs."""
    case_list = list(case_list or cases())
    return save(path, {c.id: trace_case(c, mode, inputs) for c in case_list}, {})


if __name__ == "__main__":          # python -m ssct_drjit.ci.golden OUT.npz INPUTS.npz [CASE_ID ...]: a target's outputs
    import sys
    from ..base.variant import use_variant
    use_variant()
    ids = set(sys.argv[3:])
    dump(sys.argv[1], sys.argv[2], [c for c in cases() if not ids or c.id in ids])
