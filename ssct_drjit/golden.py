"""Golden outputs: the tracer's own outputs per CI case, stored compactly in the repo
(`tests/golden.npz`) and compared on every CI run. SSCT is deterministic, so any behavioural
change to the tracer shows up here, named per case, long before an error metric moves.

A case is a `thresholds.Case` (built-in scene, roughness bucket, filter, march), traced with
default `TraceParams` on the GBuffer of `pipeline.CI_GBUFFER` at `GOLDEN_RES` (no reference:
the GBuffer render is seeded and deterministic). Stored per case: reflection (HxWx3 float32),
confidence, hit_u, hit_v (float32) and steps (uint16).

Comparison (`compare`): a pixel is *matched* when it is traced in both, hits in both or misses
in both, its hit moved by at most `HIT_PX` and its step count is equal; other traced pixels are
*flipped* (float noise can flip a near-tangent crossing). Matched pixels must agree within
|a - b| <= atol + rtol max(|a|, |b|) in reflection and confidence; at most `max_flips` pixels may
flip. The tolerances (`measure_tolerance`) come from the measured float32 noise between Dr.Jit's
loop modes (symbolic / evaluated) and thread counts (1 / all), times a safety factor, with
floors; they are stored with the outputs.
"""
from __future__ import annotations

import datetime as _dt
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SSCTError

GOLDEN_RES = (64, 48)                   # W, H
HIT_PX = 0.25                           # a hit that moves further than this (pixels) is a flip
CHANNELS = ("reflection", "confidence", "hit_u", "hit_v", "steps")
SAFETY = 10.0                           # tolerance = SAFETY x the measured noise, at least the floors
RTOL_FLOOR = 1e-5                       # ~170 float32 ulps
ATOL = 1e-6                             # radiance units; the scenes' reflections are O(0.01 .. 1)
FLIP_FLOOR = 2                          # pixels per case
DEFAULT_PATH = Path(__file__).resolve().parents[1] / "tests" / "golden.npz"


def cases():
    from .thresholds import cases as th_cases
    return th_cases()


_FRAMES: dict = {}


def case_frame(case, res=GOLDEN_RES):
    """The GBuffer (and, for the cases with the probe fallback, the probe) of a case: one
    GBuffer per scene, roughness and layer count (2 for the '-layers2' cases), its probe
    rendered the first time a case needs it."""
    from dataclasses import replace

    from .pipeline import CI_GBUFFER, CI_PROBE, FrameSpec, prepare_frame
    from .probe import get_probe
    gb = replace(CI_GBUFFER, layers=case.params().layers)    # the second layer only where traced
    spec = FrameSpec(scene=case.scene, roughness=case.roughness, res=tuple(res), gbuffer=gb,
                     probe=CI_PROBE)
    if spec not in _FRAMES:
        _FRAMES[spec] = prepare_frame(spec, with_reference=False, with_probe=False)
    f = _FRAMES[spec]
    if case.params().fallback == "probe" and f.probe is None:
        f.probe = get_probe(f.loaded, f.gbuffer, spec.probe)[0]
    return f


def case_gbuffer(case, res=GOLDEN_RES):
    return case_frame(case, res).gbuffer


def trace_case(case, res=GOLDEN_RES, mode: str = "symbolic") -> dict[str, np.ndarray]:
    """The stored outputs of one case."""
    from .trace import trace
    f = case_frame(case, res)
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
    over: int                     # matched pixels outside the value tolerance
    max_rel: float                # largest |a - b| / max(|a|, |b|, atol) over matched pixels
    mean_ratio: float             # sum(new reflection) / sum(golden reflection) over matched pixels
    max_flips: int
    ok: bool

    def line(self) -> str:
        state = "ok" if self.ok else "CHANGED"
        return (f"{self.case}: {state}: {self.over} of {self.traced} traced px over tolerance "
                f"(max rel {self.max_rel:.3g}), {self.flipped} flipped (allowed {self.max_flips}), "
                f"reflection x{self.mean_ratio:.5f}")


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


def compare(case_id: str, new: dict, old: dict, tol: dict) -> Diff:
    if new["reflection"].shape != old["reflection"].shape:
        return Diff(case_id, int(new["reflection"].shape[0] * new["reflection"].shape[1]), -1, -1,
                    float("inf"), float("nan"), tol["max_flips"], False)
    traced, flipped, matched, rel, absd, ratio = _stats(new, old)
    over = matched & (rel > tol["rtol"]) & (absd > ATOL)
    n_over, n_flip = int(over.sum()), int(flipped.sum())
    max_rel = float(rel[matched].max()) if matched.any() else 0.0
    return Diff(case_id, int(traced.sum()), n_flip, n_over, max_rel, float(ratio), int(tol["max_flips"]),
                n_over == 0 and n_flip <= tol["max_flips"])


def measure_tolerance(case_list=None, res=GOLDEN_RES, progress=None) -> tuple[dict, dict[str, dict]]:
    """Trace every case symbolic (all threads), evaluated and with one Dr.Jit thread; the
    largest per-pixel relative difference and flip count between them give the tolerance.
    Returns (tolerance, the symbolic outputs by case id: what the golden file stores)."""
    import drjit as dr
    case_list = list(case_list or cases())
    worst_rel, worst_flip, per_mode, outputs = 0.0, 0, {}, {}
    n0 = dr.thread_count()
    for i, c in enumerate(case_list):
        base = outputs[c.id] = trace_case(c, res, "symbolic")
        others = {"evaluated": trace_case(c, res, "evaluated")}
        dr.set_thread_count(1)
        try:
            others["1 thread"] = trace_case(c, res, "symbolic")
        finally:
            dr.set_thread_count(n0)
        for name, o in others.items():
            traced, flipped, matched, rel, _, _ = _stats(o, base)
            r = float(rel[matched].max()) if matched.any() else 0.0
            worst_rel, worst_flip = max(worst_rel, r), max(worst_flip, int(flipped.sum()))
            m = per_mode.setdefault(name, {"max_rel": 0.0, "max_flips": 0})
            m["max_rel"], m["max_flips"] = max(m["max_rel"], r), max(m["max_flips"], int(flipped.sum()))
        if progress:
            progress(i + 1, len(case_list), c)
    return ({"rtol": max(RTOL_FLOOR, SAFETY * worst_rel), "max_flips": max(FLIP_FLOOR, int(SAFETY * worst_flip)),
             "measured": per_mode, "safety": SAFETY, "rtol_floor": RTOL_FLOOR, "flip_floor": FLIP_FLOOR,
             "hit_px": HIT_PX, "atol": ATOL}, outputs)


def save(path, outputs: dict[str, dict], meta: dict) -> Path:
    """One compressed .npz (case/channel arrays + a JSON 'meta'), written to a temporary name
    and renamed."""
    path = Path(path)
    arrays = {f"{cid}/{k}": v for cid, o in outputs.items() for k, v in o.items()}
    arrays["meta"] = np.frombuffer(json.dumps(meta, indent=1).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load(path=DEFAULT_PATH) -> tuple[dict, dict[str, dict]]:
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


def update(path=DEFAULT_PATH, res=GOLDEN_RES, case_list=None, progress=None) -> tuple[Path, list[Diff]]:
    """Measure the tolerance, trace every case, write the file; returns the diffs against the
    previous file (empty when there was none) so the caller can say what changed."""
    from .sweep import code_version
    case_list = list(case_list or cases())
    tol, outputs = measure_tolerance(case_list, res, progress)
    old = {}
    if Path(path).is_file():
        try:
            old_meta, old = load(path)
        except SSCTError:
            old_meta = {}
        if old_meta.get("res") != f"{res[0]}x{res[1]}":
            old = {}                      # another resolution: nothing to compare or keep
    diffs = [compare(cid, o, old[cid], tol) for cid, o in outputs.items() if cid in old]
    # cases not re-measured (e.g. `--scene` given) keep their golden outputs
    outputs = {**{cid: o for cid, o in old.items() if cid not in outputs}, **outputs}
    from .trace import TraceParams
    meta = {"res": f"{res[0]}x{res[1]}", "tolerance": tol, "code_version": code_version(),
            "params": TraceParams().to_dict(),
            "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "variant": _variant(), "cases": list(outputs)}
    return save(path, outputs, meta), diffs


def changed_defaults(meta: dict) -> list[str]:
    """'name: recorded -> now' for every TraceParams default that differs from the one the
    golden outputs were recorded with (a changed default is a behaviour change for every user,
    even where no CI case exercises it, e.g. max_steps above the steps any case takes)."""
    from .trace import TraceParams
    now, rec = TraceParams().to_dict(), meta.get("params", {})
    return [f"{k}: {rec.get(k, '(absent)')!r} -> {now.get(k, '(absent)')!r}"
            for k in sorted(set(now) | set(rec)) if rec.get(k, None) != now.get(k, None)
            or (k in now) != (k in rec)]


def _variant() -> str:
    from .variant import active_variant
    return active_variant() or ""


def write_artifacts(out_dir, new: dict, old: dict) -> list[Path]:
    """EXRs of the new and golden reflection and their difference, and the flipped pixels."""
    from .exr import write_exr
    out = Path(out_dir)
    rgb = lambda a: {c: a[..., i].astype(np.float32) for i, c in enumerate("RGB")}  # noqa: E731
    traced, flipped, *_ = _stats(new, old)
    return [write_exr(out / "golden_new.exr", {**rgb(new["reflection"]), "confidence": new["confidence"]}),
            write_exr(out / "golden_old.exr", {**rgb(old["reflection"]), "confidence": old["confidence"]}),
            write_exr(out / "golden_diff.exr", {**rgb(new["reflection"] - old["reflection"]),
                                                "flipped": flipped.astype(np.float32)})]
