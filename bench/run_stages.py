"""Where `ssct run`'s time goes on one scene, with the reference's estimator before 'split'
('direct', 2 calls per lobe sample) and with the defaults: every stage's seconds from the run's
summary.json, the reference's spp and noise, and the machine and its load.

    python bench/run_stages.py [--scene ../shared/scenes/real/elevator-room/elevator_room.xml]
                               [--res 320x180] [-o bench/results/elevator-room]

Each run gets an empty reference cache (its reference is rendered, not read). Writes
<out>/run_stages.md and .json.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import RESULTS, ROOT, header, parser, write

RUNS = {"before ('direct', 2 calls)": ["--estimator", "direct", "--direct-samples", "2"], "after (defaults)": []}


def main(argv=None) -> int:
    from ssct_drjit.base.timing import load_1min, timed
    ap = parser(__doc__, output=RESULTS / "elevator-room", output_type=Path)
    ap.add_argument("--scene", default=str(ROOT.parent / "shared/scenes/real/elevator-room/elevator_room.xml"))
    ap.add_argument("--res", default="320x180")
    a = ap.parse_args(argv)
    if a.scene.endswith(".xml") and not Path(a.scene).is_file():
        sys.exit(f"run_stages: {a.scene}: no such scene file (../shared beside the repository?)")
    load0 = load_1min()
    rev = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    out = {}
    for label, extra in RUNS.items():
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "ssct_drjit.cli", "run", a.scene, "--res", a.res, "-o", f"{tmp}/run", *extra]
            wall = timed(lambda: subprocess.run(cmd, check=True, env={**os.environ, "SSCT_CACHE_DIR": f"{tmp}/cache", "CI": "1"}),
                         kernels=False, sync=False).wall_s
            s = json.loads(Path(f"{tmp}/run/summary.json").read_text())
        out[label] = {"wall_s": wall, "timings": s["timings"], "reference": s["reference"], "load": load_1min()}
    stages = list(dict.fromkeys(k for r in out.values() for k in r["timings"]))
    after = "each run " + ", ".join(f"{r['load']:.2f}" for r in out.values())
    lines = [header("run_stages", argv, load0, after) + f"; code {rev or '?'}. `ssct run` at {a.res}, an empty "
             "reference cache each time.", "",
             "| stage (s) | " + " | ".join(out) + " |", "|---|" + "---|" * len(out)]
    for k in stages:
        lines.append(f"| {k} | " + " | ".join(f"{r['timings'].get(k, float('nan')):.3g}" for r in out.values()) + " |")
    lines.append("| the whole command (process start to exit) | " + " | ".join(f"{r['wall_s']:.1f}" for r in out.values()) + " |")
    lines.append("| reference: noise / target | " + " | ".join(
        f"{r['reference']['noise_level']:.3f} / {r['reference']['target']:g}" for r in out.values()) + " |")
    lines.append("| reference: mean / max spp (cap) | " + " | ".join(
        f"{r['reference']['spp_mean']:.0f} / {r['reference']['spp']} ({r['reference']['spp_cap']})" for r in out.values()) + " |")
    write(a.output, "run_stages.md", "\n".join(lines).replace(str(ROOT.parent) + os.sep, "../") + "\n")
    (a.output / "run_stages.json").write_text(json.dumps(out, indent=1, default=str).replace(str(ROOT.parent) + os.sep, "../") + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
