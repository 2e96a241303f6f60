"""A CI gate for an implementation outside the suite: its images of exported frames
(`exchange`) scored and compared with thresholds recorded from a baseline's images.

`record` scores a baseline's images and writes a thresholds TOML: per frame, metric and mask,
threshold = value (1 + SIGMAS x the pooled relative spread over reference seeds + REL_FLOOR), the
rule of the suite's own CI thresholds (`thresholds.threshold_of`) with a single image's value in
place of the seed mean, and never tighter than the metric's reference noise floor (the error of an
image as good as the reference allows). `check` scores images against such a file: one result per
(frame, metric, mask), each passed or failed; `junit_xml` writes them for a CI system.
"""
from __future__ import annotations

import datetime as _dt
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..reference import status as reference_status
from ..base.errors import SSCTError

FORMAT = "ssct-gate"
VERSION = 1
DEFAULT_METRICS = ("relmse", "flip-hdr")
DEFAULT_MASKS = ("glossy", "onscreen", "offscreen")
SIGMAS = 6.0
REL_FLOOR = 0.003
# the pooled relative sd of each metric over reference seeds (tests/thresholds.toml [meta]
# pooled_rel_sd, 32x24 at 5% reference noise; tests/test_gate.py checks these are not below it);
# metrics without one use the largest
POOLED_REL_SD = {"relmse": 0.011, "flip-hdr": 0.005}


def margin(metric: str, run_rel_sd: float = 0.0) -> float:
    """SIGMAS x the larger of the metric's pooled relative sd over reference seeds and the
    baseline's own relative sd over its runs (seeds of a stochastic implementation), + REL_FLOOR."""
    pooled = POOLED_REL_SD.get(metric, max(POOLED_REL_SD.values()))
    return SIGMAS * max(pooled, run_rel_sd if math.isfinite(run_rel_sd) else 0.0) + REL_FLOOR


def threshold_for(row, run_rel_sd: float = 0.0) -> float:
    """The threshold of a baseline's metric row (see the module docstring), 4 significant digits
    away from the baseline; `run_rel_sd`: the baseline's relative sd over several runs."""
    v, floor = float(row.value), row.noise_floor
    m = margin(row.metric, run_rel_sd)
    if row.higher_is_better:
        t = v * (1 - m) if v > 0 else v - m
        t = min(t, floor) if floor is not None and math.isfinite(floor) else t
        return _round(t, down=True)
    t = v * (1 + m) if v >= 0 else v + m
    t = max(t, floor) if floor is not None and math.isfinite(floor) else t
    return _round(t, down=False)


def _round(x: float, down: bool) -> float:
    if not math.isfinite(x) or x == 0:
        return x
    e = math.floor(math.log10(abs(x))) - 3
    q = x / 10.0 ** e
    return (math.floor(q) if down else math.ceil(q)) * 10.0 ** e


def select_frames(exports, frames) -> list:
    """The exports named in `frames` (all where None), in the order given; an unknown name is an
    SSCTError that lists the known ones."""
    if not frames:
        return list(exports)
    by = {e.frame: e for e in exports}
    unknown = [f for f in frames if f not in by]
    if unknown:
        raise SSCTError(f"--frame {', '.join(unknown)}: no such export (frames: {', '.join(by)})")
    return [by[f] for f in dict.fromkeys(frames)]


def pair_images(images, exports, warn=None) -> list[tuple[Path, object]]:
    """(image path, exchange.Export) pairs: one image and one export, or a folder of images
    named '<frame>.exr' (the suffix in any case) against a folder of exports; every export needs
    its image, and an image that matches no export is said (`warn`)."""
    images = Path(images)
    if images.is_file():
        if len(exports) != 1:
            raise SSCTError(f"{images}: one image, {len(exports)} exports: name its frame with --frame, or name "
                            "the images '<frame>.exr' in a folder (frames: " + ", ".join(e.frame for e in exports) + ")")
        return [(images, exports[0])]
    if not images.is_dir():
        raise SSCTError(f"{images}: no such file or folder")
    found = {p.stem: p for p in sorted(images.iterdir()) if p.suffix.lower() == ".exr" and p.is_file()}
    pairs, missing = [], []
    for e in exports:
        p = found.get(e.frame)
        (pairs.append((p, e)) if p is not None else missing.append(f"{e.frame}.exr"))
    if missing:
        raise SSCTError(f"{images}: no image for frame(s) {', '.join(missing)}")
    stray = sorted(set(found) - {e.frame for e in exports})
    if stray and warn:
        warn(f"{images}: {', '.join(found[s].name for s in stray)} match no export frame here (not scored)")
    return pairs


def _score_pairs(pairs, metrics, masks, accept_implausible, warn):
    from .exchange import check_test_image, score
    tests = [(p, e, check_test_image(p, e, accept_implausible, warn)) for p, e in pairs]   # all checked first
    return [(p, e, score(t, e, metrics, masks)) for p, e, t in tests]


def record(images, exports_path, out, metrics=DEFAULT_METRICS, masks=DEFAULT_MASKS,
           accept_implausible: bool = False, warn=None, command: str = "", frames=None) -> Path:
    """Score a baseline's images and write the thresholds TOML (temporary file, then rename)."""
    from .exchange import find_exports
    from ..base.files import write_text_atomic
    from ..measure.metrics import METRICS
    for m in metrics:
        if m not in METRICS:
            raise SSCTError(f"--metric {m}: unknown, choose from {', '.join(METRICS)}")
    exports = select_frames(find_exports(exports_path), frames)
    runs = [images] if isinstance(images, (str, Path)) else list(images)
    scored_runs = [_score_pairs(pair_images(r, exports, warn), metrics, masks, accept_implausible, warn)
                   for r in runs]
    for w in reference_warnings(exports) if warn else ():
        warn(f"thresholds recorded on it: {w}")
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    lines = ["# CI thresholds of an implementation's images (`ssct check` compares against them).",
             f"# Written by: {command or 'ssct thresholds record'}", f"# Date: {date}",
             "# threshold = baseline x (1 + 6 x the larger of the pooled relative sd over reference seeds and "
             "the baseline's relative sd over its runs + 0.003), never below the metric's reference noise floor",
             "# (higher-is-better metrics: below, and never above it); rounded away from the baseline. "
             f"Baseline: the mean over {len(runs)} run(s).",
             "", "[meta]", f'format = "{FORMAT}"', f"version = {VERSION}",
             "metrics = [" + ", ".join(f'"{m}"' for m in metrics) + "]",
             "masks = [" + ", ".join(f'"{m}"' for m in masks) + "]", f"runs = {len(runs)}", ""]
    n = 0
    from dataclasses import replace as _replace
    for k, (path, e, rows) in enumerate(scored_runs[0]):
        for j, r in enumerate(rows):
            vals = [float(run[k][2][j].value) for run in scored_runs]
            if not all(math.isfinite(v) for v in vals):
                continue              # an empty mask on this frame: nothing to gate
            mean = sum(vals) / len(vals)
            sd = (sum((v - mean) ** 2 for v in vals) / (len(vals) - 1)) ** 0.5 if len(vals) > 1 else 0.0
            rel_sd = sd / abs(mean) if mean else 0.0
            row = _replace(r, value=mean)
            lines += ["[[threshold]]", f'frame = "{e.frame}"', f'metric = "{r.metric}"', f'mask = "{r.mask}"',
                      f"baseline = {mean!r}", f"threshold = {threshold_for(row, rel_sd)!r}",
                      f"noise_floor = {float(r.noise_floor)!r}" if r.noise_floor is not None else "noise_floor = nan",
                      f"higher_is_better = {'true' if r.higher_is_better else 'false'}",
                      f'baseline_image = "{path.name}"', f"runs = {len(vals)}", f"run_rel_sd = {rel_sd!r}", ""]
            n += 1
    text = "\n".join(lines)
    tomllib.loads(text)
    if n == 0:
        raise SSCTError(f"{runs[0]}: no finite metric value to record")
    return write_text_atomic(Path(out), text)


# each [[threshold]] key and the TOML type it must have
ENTRY_TYPES = {"frame": (str, "a string"), "metric": (str, "a string"), "mask": (str, "a string"),
               "threshold": ((int, float), "a number"), "higher_is_better": (bool, "true or false")}


def load(path) -> tuple[dict, list[dict]]:
    """The thresholds file's [meta] and [[threshold]] entries, every key type-checked: one line
    naming the file, the entry and the key for anything malformed."""
    from ..base.files import read_toml
    d = read_toml(Path(path), "no thresholds file (record one with `ssct thresholds record`)")
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise SSCTError(f"{path}: 'meta' must be a table ([meta]), got {type(meta).__name__} {meta!r}")
    if meta.get("format") != FORMAT:
        raise SSCTError(f"{path}: not an {FORMAT} thresholds file (key meta.format is {meta.get('format')!r}; "
                        "the suite's own tests/thresholds.toml is not one)")
    version = meta.get("version", VERSION)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise SSCTError(f"{path}: meta.version must be a whole number >= 1, got {version!r}")
    if version > VERSION:
        raise SSCTError(f"{path}: meta.version {version}, this suite reads up to {VERSION} (a newer suite wrote it)")
    entries = d.get("threshold", [])
    if not isinstance(entries, list) or not all(isinstance(t, dict) for t in entries):
        raise SSCTError(f"{path}: 'threshold' must be an array of tables ([[threshold]] entries)")
    for i, t in enumerate(entries):
        for k, (types, what) in ENTRY_TYPES.items():
            if k not in t:
                raise SSCTError(f"{path}: [[threshold]] entry {i + 1} lacks key '{k}'")
            v = t[k]
            if not isinstance(v, types) or (k != "higher_is_better" and isinstance(v, bool)):
                raise SSCTError(f"{path}: [[threshold]] entry {i + 1}: key '{k}' must be {what}, got {v!r}")
        if not math.isfinite(float(t["threshold"])):
            raise SSCTError(f"{path}: [[threshold]] entry {i + 1}: key 'threshold' must be finite, got {t['threshold']!r}")
    if not entries:
        raise SSCTError(f"{path}: no [[threshold]] entries")
    return meta, entries


@dataclass
class Result:
    frame: str
    metric: str
    mask: str
    value: float
    threshold: float
    higher_is_better: bool
    image: str
    reference_converged: bool | None = None     # the export's reference (None: no record)

    @property
    def state(self) -> str:
        """'PASSED' or 'FAILED', marked where the export's reference did not converge."""
        return reference_status.mark("PASSED" if self.passed else "FAILED", self.reference_converged is False)

    @property
    def passed(self) -> bool:
        if not math.isfinite(self.value):
            return False
        return self.value >= self.threshold if self.higher_is_better else self.value <= self.threshold

    @property
    def name(self) -> str:
        return f"{self.frame}::{self.metric}[{self.mask}]"


def check(images, exports_path, thresholds_path, accept_implausible: bool = False, warn=None,
          frames=None) -> list[Result]:
    """Score `images` and compare every (frame, metric, mask) of the thresholds file, or of
    the frames named in `frames` only (a subset of a multi-frame gate)."""
    from .exchange import find_exports
    meta, entries = load(thresholds_path)
    exports = find_exports(exports_path)
    if frames:
        gated = {t["frame"] for t in entries}
        unknown = [f for f in frames if f not in gated]
        if unknown:
            raise SSCTError(f"--frame {', '.join(unknown)}: no thresholds for it in {thresholds_path} "
                            f"(frames: {', '.join(sorted(gated))})")
        entries = [t for t in entries if t["frame"] in set(frames)]
    frames = {t["frame"] for t in entries}
    unknown = sorted(frames - {e.frame for e in exports})
    if unknown:
        raise SSCTError(f"{thresholds_path}: frame(s) {', '.join(unknown)} have thresholds but no export in "
                        f"{exports_path}")
    exports = [e for e in exports if e.frame in frames]
    metrics = sorted({t["metric"] for t in entries})
    masks = sorted({t["mask"] for t in entries})
    scored = _score_pairs(pair_images(images, exports, warn), metrics, masks, accept_implausible, warn)
    values = {(e.frame, r.metric, r.mask): (r.value, p.name) for p, e, rows in scored for r in rows}
    conv = {e.frame: reference_status.status(e.reference.info)["converged"] for e in exports}
    for w in reference_warnings(exports) if warn else ():
        warn(w)
    return [Result(t["frame"], t["metric"], t["mask"], float(values[(t["frame"], t["metric"], t["mask"])][0]),
                   float(t["threshold"]), bool(t["higher_is_better"]), values[(t["frame"], t["metric"], t["mask"])][1],
                   conv[t["frame"]])
            for t in entries]


def reference_warnings(exports) -> list[str]:
    """One line per export whose reference did not converge (`reference_status.warning`)."""
    out = []
    for e in exports:
        w = reference_status.warning(reference_status.status(e.reference.info))
        if w:
            out.append(f"{e.frame}: {w}")
    return out


def summary(results: list[Result]) -> str:
    """'N passed, M failed' (pytest's closing line), then how many rest on an unconverged reference."""
    failed = sum(not r.passed for r in results)
    line = f"{len(results) - failed} passed, {failed} failed" if failed else f"{len(results)} passed"
    bad = [r for r in results if r.reference_converged is False]
    if bad:
        frames = ", ".join(dict.fromkeys(r.frame for r in bad))
        line += f"; {len(bad)} on an unconverged reference ({frames})"
    return line


def junit_xml(results: list[Result], path, suite: str = "ssct-check") -> Path:
    """A JUnit XML file: one testcase per (frame, metric, mask), a failure where it fails."""
    from ..base.files import write_text_atomic
    failed = sum(not r.passed for r in results)
    out = ['<?xml version="1.0" encoding="utf-8"?>',
           f'<testsuites><testsuite name={quoteattr(suite)} tests="{len(results)}" failures="{failed}" errors="0">']
    for r in results:
        cmp_ = ">=" if r.higher_is_better else "<="
        case = f'<testcase classname={quoteattr(r.frame)} name={quoteattr(f"{r.metric}[{r.mask}]")}'
        note = ('<properties><property name="reference" value="unconverged"/></properties>'
                if r.reference_converged is False else "")
        if r.passed:
            out.append(case + (f">{note}</testcase>" if note else "/>"))
        else:
            msg = f"{r.metric} on {r.mask}: {r.value:.6g}, must be {cmp_} {r.threshold:.6g} ({r.image})"
            if note:
                msg += " (reference unconverged)"
            out.append(case + f">{note}<failure message={quoteattr(msg)}/></testcase>")
    out.append("</testsuite></testsuites>")
    return write_text_atomic(Path(path), "\n".join(out) + "\n")
