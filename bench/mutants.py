"""What the CI checks catch: each mutant is one small change to the tracer, applied to a
temporary copy of the repository, which then runs the checks.

    python bench/mutants.py [--only NAME ...] [--quick] [-o bench/results]
    make mutants                      # --quick, into bench/results

Per mutant: the golden-output check (`tests/test_golden.py`) and the error thresholds
(`tests/test_thresholds.py`) run in full (which cases fail: the caught counts), then, unless
`--quick`, the rest of the default test run with `-x` (the first other test that fails, and the
wall time to it, or of the whole run when none fails). The golden and threshold cases read the
committed inputs (tests/data), which no mutant touches; the other tests' references are rendered
once into the tests' cache shared by every run ($SSCT_TEST_CACHE_DIR, else .cache/test-references).
Writes <out>/mutants.md and mutants.json.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from _common import RESULTS, ROOT, header, parser
from ssct_drjit.base.timing import load_1min, timed

SCREEN = "ssct_drjit/trace/screen.py"
SSCT = "ssct_drjit/trace/ssct.py"
MARCH = "ssct_drjit/trace/march.py"
GGX = "ssct_drjit/trace/ggx.py"
RESOLVE = "ssct_drjit/trace/resolve.py"
CONSTANTS = "ssct_drjit/trace/constants.py"
FALLBACK = "ssct_drjit/trace/fallback.py"
LOOKUP = "ssct_drjit/prefilter/lookup.py"
CLUSTER = "ssct_drjit/prefilter/cluster.py"
GAUSSIAN = "ssct_drjit/prefilter/gaussian.py"
PROBE = "ssct_drjit/probe/lookup.py"
HIZ = "ssct_drjit/trace/hiz.py"


@dataclass(frozen=True)
class Mutant:
    name: str
    kind: str
    path: str
    old: str
    new: str
    count: int = 1          # occurrences of `old` the mutant replaces (all of them)


def _default(field_name: str, old: str, new: str, pct: str) -> Mutant:
    kind, path = _SETTINGS[field_name]
    return Mutant(f"default {field_name} {old} -> {new} ({pct})", "parameter default", path,
                  f"{field_name}: {kind} = setting({old},", f"{field_name}: {kind} = setting({new},")


# each setting's type and the part that declares it (base.settings.setting beside its code)
_SETTINGS = {"max_steps": ("int", MARCH), "growth": ("float", MARCH), "refine_steps": ("int", MARCH),
             "thickness": ("float", MARCH), "epsilon": ("float", MARCH), "edge_fade": ("float", SCREEN),
             "initial_step_px": ("float", MARCH), "max_cone_angle": ("float", "ssct_drjit/trace/cones.py"),
             "max_rejections": ("int", MARCH)}

_SHADE = "return (finite3(reflection, T),"
_LEVEL = "return dr.clip(dr.log2(dr.maximum(2.0 * radius_px, 1.0)), 0.0, top)"


def _scale(f: str) -> Mutant:
    return Mutant(f"reflection x {f}", "radiance scale", SCREEN, _SHADE, _SHADE.replace("(reflection", f"({f} * reflection", 1))


def _level_bias(b: str) -> Mutant:
    return Mutant(f"filter level + {b}", "level bias", LOOKUP, _LEVEL, _LEVEL.replace(")), 0.0", f")) + {b}, 0.0"))


MUTANTS = [
    _scale("0.98"), _scale("0.97"), _scale("0.9"),
    _default("max_steps", "100", "75", "-25%"),
    _default("growth", "1.5", "1.875", "+25%"),
    _default("refine_steps", "30", "22", "-25%"),
    _default("thickness", "0.1", "0.125", "+25%"),
    _default("epsilon", "0.01", "0.0125", "+25%"),
    _default("edge_fade", "0.1", "0.125", "+25%"),
    _default("initial_step_px", "1.0", "1.25", "+25%"),
    _default("max_cone_angle", "MAX_CONE_ANGLE", "MAX_CONE_ANGLE * 1.25", "+25%"),
    _default("max_rejections", "4", "3", "-25%"),
    _level_bias("1"), _level_bias("0.25"),
    Mutant("GGX_ENERGY_SHARE 0.5 -> 0.625", "cone mapping", CONSTANTS,
           "GGX_ENERGY_SHARE = 0.5 ", "GGX_ENERGY_SHARE = 0.625 "),
    Mutant("cone radius x 1.25 at the hit's lookup", "cone mapping", SSCT,
           "footprint(s.P, R, hit.t, tan_cone, pref, screen)",
           "footprint(s.P, R, hit.t, 1.25 * tan_cone, pref, screen)"),
    Mutant("accept: no epsilon test", "dropped validation", MARCH,
           "good = inside & dr.isfinite(z_scene) & (dr.abs(Q.z - z_scene) < opaque.epsilon * z_scene)",
           "good = inside & dr.isfinite(z_scene)", 2),      # layer 0's and layer 1's acceptance
    Mutant("accept: no back-facing normal test", "dropped validation", MARCH,
           "return good & (dr.dot(n_hit, R) <= 0)", "return good"),     # the one-layer accept
    Mutant("first-hit march (the default): no thickness test", "dropped validation", MARCH,
           "crosses = (Q.z > z_scene) & (dr.minimum(z_a, Q.z) < z_back)", "crosses = (Q.z > z_scene)"),
    Mutant("growing march without first hit: no thickness test", "dropped validation", MARCH,
           "hit = on_screen & (Q.z > z_scene) & (dr.minimum(z_prev, Q.z) < z_back)",
           "hit = on_screen & (Q.z > z_scene)"),
    # the probe fallback and stochastic SSR (issue 14)
    Mutant("probe: level from alpha, not sqrt(alpha)", "probe", PROBE,
           "lvl = dr.clip(dr.sqrt(dr.maximum(alpha, 0.0)) * (pv.levels - 1.0)",
           "lvl = dr.clip(dr.maximum(alpha, 0.0) * (pv.levels - 1.0)"),
    Mutant("default probe_parallax True -> False", "probe", FALLBACK,
           "probe_parallax: bool = setting(True,", "probe_parallax: bool = setting(False,"),
    Mutant("probe: blend by confidence, not 1 - confidence", "probe", SSCT,
           "radiance += (1.0 - conf) * probe_radiance(", "radiance += conf * probe_radiance("),
    Mutant("sssr: weight without G1(l)", "sssr", GGX,
           "g1 = dr.select(r_l.z > 0, 1.0 / (1.0 + smith_lambda(r_l, alpha)), 0.0)",
           "g1 = dr.select(r_l.z > 0, 1.0, 0.0)"),
    Mutant("sssr resolve: samples not divided by their pdf", "sssr", RESOLVE,
           "w = dr.select(use & (n_l > 0) & dr.isfinite(f), f / dr.maximum(pdf, 1e-30), 0.0)",
           "w = dr.select(use & (n_l > 0) & dr.isfinite(f), f, 0.0)"),
    # the second depth layer and the edge-aware depth filter (issue 16)
    Mutant("layers: the slab's back ignores layer 1", "layers", HIZ,
           "return z_front, dr.select(closes, z1, z_front * (1.0 + thickness)), dr.select(closes, z1, dr.inf)",
           "return z_front, z_front * (1.0 + thickness), dr.select(closes, z1, dr.inf)"),
    Mutant("layers: no hit through layer 1 from behind", "layers", MARCH,
           "on1 = hit & dr.isfinite(z_1) & (P.z + t_prev * R.z > z_1)", "on1 = hit & False"),
    Mutant("layers: layer-1 hits shaded from layer 0's direct", "layers", SCREEN,
           '+ pf.sample(pref, "direct1", u, v, mip_level, ok & on1))',
           '+ pf.sample(pref, "direct", u, v, mip_level, ok & on1))'),
    Mutant("edge: lookups ignore the ray's depth (nearest tap)", "edge depth", LOOKUP,
           "return _sample_depth_edge(pref, name, u, v, mip_level, active, guide)",
           "return _sample_depth_edge(pref, name, u, v, mip_level, active, None)"),
    Mutant("edge: EDGE_TOLERANCE 0.1 -> 0.125 (+25%)", "edge depth", CLUSTER,
           "EDGE_TOLERANCE = 0.1        #", "EDGE_TOLERANCE = 0.125      #"),
    Mutant("edge: Gaussian passes anchored at the nearest tap, not the centre", "edge depth", GAUSSIAN,
           "centre, ops, fallback=list(range(len(wo))))", "list(range(len(wo))), ops, fallback=None)"),
]


def copy_repo(dest: Path) -> None:
    """The tracked and untracked-but-not-ignored files of the repository."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)


def apply(dest: Path, m: Mutant) -> None:
    p = dest / m.path
    text = p.read_text()
    n = text.count(m.old)
    if n != m.count:
        raise SystemExit(f"mutant '{m.name}': {m.path} holds the original text {n} times, not {m.count}")
    p.write_text(text.replace(m.old, m.new))


def pytest(dest: Path, env: dict, args: list[str], timeout: int = 1800) -> tuple[list[str], float, str]:
    """(failed test ids, wall seconds, last line) of one pytest run in `dest`."""
    run = timed(lambda: subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf", *args],
                                       cwd=dest, env=env, capture_output=True, text=True, timeout=timeout),
                kernels=False, sync=False)
    r, wall = run.result, run.wall_s
    failed = re.findall(r"^FAILED (\S+)", r.stdout, re.M) + re.findall(r"^ERROR (\S+)", r.stdout, re.M)
    last = (r.stdout.strip().splitlines() or [""])[-1]
    return failed, wall, last


def check_applies(mutants) -> None:
    """Every mutant's original text is in the code as many times as it says, before any runs
    (a mutant that stopped applying is found in a second, not after the others' hour)."""
    for m in mutants:
        n = (ROOT / m.path).read_text().count(m.old)
        if n != m.count:
            raise SystemExit(f"mutant '{m.name}': {m.path} holds the original text {n} times, not {m.count}")


def run(mutants, quick: bool, cache: Path, progress=print) -> list[dict]:
    check_applies(mutants)
    rows = []
    for m in [None, *mutants]:
        with tempfile.TemporaryDirectory(prefix="mutant-") as d:
            dest = Path(d)
            copy_repo(dest)
            if m is not None:
                apply(dest, m)
            env = {**os.environ, "PYTHONPATH": str(dest), "SSCT_TEST_CACHE_DIR": str(cache), "CI": "1"}
            golden_failed, t_golden, last_g = pytest(dest, env, ["tests/test_golden.py"])
            th_failed, t_th, last_t = pytest(dest, env, ["tests/test_thresholds.py"])
            row = {"mutant": "none (the code as committed)" if m is None else m.name,
                   "kind": "" if m is None else m.kind,
                   "golden_failed": len([f for f in golden_failed if "::test_golden[" in f]),
                   "threshold_failed": len([f for f in th_failed if "::test_threshold[" in f]),
                   "golden_other": [f for f in golden_failed if "::test_golden[" not in f],
                   "threshold_other": [f for f in th_failed if "::test_threshold[" not in f],
                   "golden_s": t_golden, "thresholds_s": t_th, "golden_last": last_g, "thresholds_last": last_t}
            if not quick:
                others, t_rest, last = pytest(dest, env, ["-x", "--ignore=tests/test_golden.py",
                                                          "--ignore=tests/test_thresholds.py"])
                row.update(other_failed=others[:1], rest_s=t_rest, rest_last=last)
            rows.append(row)
            progress(f"  {row['mutant']}: golden {row['golden_failed']}, thresholds {row['threshold_failed']}"
                     + ("" if quick else f", other tests {row['other_failed'] or '-'}"))
    return rows


def table(rows, n_golden: int, n_thresholds: int, quick: bool) -> str:
    head = ("| mutant | kind | golden cases failing (of %d) | threshold cases failing (of %d) |%s caught by |\n"
            "|---|---|---|---|%s---|\n") % (n_golden, n_thresholds, "" if quick else " first other test failing |",
                                           "" if quick else "---|")
    lines = []
    for r in rows:
        by = [n for n, k in (("golden outputs", "golden_failed"), ("thresholds", "threshold_failed")) if r[k]]
        if any("todays_defaults" in f for f in r["golden_other"]):
            by.append("golden's recorded defaults")
        by += [f.split("::")[-1] for f in r["golden_other"] + r["threshold_other"] if "todays_defaults" not in f]
        if not quick and r.get("other_failed"):
            by.append("other tests")
        other = "" if quick else f" {r['other_failed'][0] if r.get('other_failed') else '-'} |"
        lines.append(f"| {r['mutant']} | {r['kind']} | {r['golden_failed']} | {r['threshold_failed']} |{other} "
                     f"{', '.join(by) or ('nothing (as it should be)' if not r['kind'] else 'NOTHING')} |")
    return head + "\n".join(lines)


def main(argv=None) -> int:
    ap = parser(__doc__, paragraph=True, output=str(RESULTS))
    ap.add_argument("--only", nargs="+", default=None, help="mutant names (substrings) to run")
    ap.add_argument("--quick", action="store_true", help="golden and threshold checks only")
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or any(s in m.name for s in args.only)]
    # the tests' own reference cache (its keys hold the reference code, which no mutant touches)
    cache = Path(os.environ.get("SSCT_TEST_CACHE_DIR") or ROOT / ".cache" / "test-references")
    t0, before = time.perf_counter(), load_1min()
    print(f"{len(mutants)} mutants (+ the unmutated code); references cached in {cache}", file=sys.stderr)
    rows = run(mutants, args.quick, cache, progress=lambda s: print(s, file=sys.stderr, flush=True))
    from ssct_drjit.ci import golden, thresholds as th
    n_golden = len(golden.cases())
    n_th = len(th.load(ROOT / th.REPO_FILE)[1])
    cmd = "python bench/mutants.py" + (" --quick" if args.quick else "") + \
        (" --only " + " ".join(repr(s) for s in args.only) if args.only else "")
    base = rows[0]
    wall = time.perf_counter() - t0
    text = (header("mutants", None, before, load_1min(), cmd=cmd) + f"\n\n{wall:.0f} s in all. Unmutated code: golden "
            f"check {base['golden_s']:.0f} s, thresholds {base['thresholds_s']:.0f} s"
            + ("" if args.quick else f", the rest of the default run {base['rest_s']:.0f} s") + ".\n\n"
            + table(rows, n_golden, n_th, args.quick) + "\n"
            + ("\n--quick: the golden and threshold checks only; a mutant they miss (NOTHING) may fail another "
               "test of the default run, which the run without --quick names.\n" if args.quick else ""))
    print(text)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mutants.md").write_text(text)
    (out / "mutants.json").write_text(json.dumps({"command": cmd, "load_1m_before": before, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
