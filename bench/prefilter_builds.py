"""What freezing the pre-filter builds saves: `ssct bench` twice in this run, once with every build
traced (`SSCT_FREEZE_BUILDS=0`) and once replayed (the default), each in a fresh process.

    python bench/prefilter_builds.py [--res 160x120 256x192 512x384] [--repeats 5] [-o bench/results]

Per frame (spheres, every pre-filter, the default march): the warm pre-filter stage and frame
(ms, median of --repeats), wall / kernels, and the frame over MIP's. Writes
<out>/prefilter_builds.md with the command, the CPU and the load average around each run.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import RESULTS, ROOT, parser, write

FILTERS = ("mip", "gaussian", "gaussian-pyramid")


def run_bench(res: list[str], repeats: int, freeze: bool) -> tuple[dict, str]:
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "SSCT_FREEZE_BUILDS": "1" if freeze else "0"}
        cmd = [sys.executable, "-m", "ssct_drjit.cli", "bench", "--res", *res, "--repeats", str(repeats), "-o", d]
        subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True, text=True)
        data = json.loads((Path(d) / "frame_time.json").read_text())
    frames = {(f"{f['width']}x{f['height']}", f["filter"]): f for f in data["frames"]}   # "X, march as written" apart
    return frames, data["command"]


def main(argv=None):
    from ssct_drjit.base.timing import load_1min
    ap = parser(__doc__, paragraph=True, repeats=5, output=str(RESULTS))
    ap.add_argument("--res", nargs="+", default=["160x120", "256x192", "512x384"])
    args = ap.parse_args(argv)
    runs = {}
    for freeze in (False, True):
        load0 = load_1min()
        frames, head = run_bench(args.res, args.repeats, freeze)
        runs[freeze] = (frames, head, load0, load_1min())
    lines = [f"`python bench/prefilter_builds.py --res {' '.join(args.res)} --repeats {args.repeats}`", "",
             "Each run is `ssct bench` in a fresh process: " + runs[True][1] + ".", "",
             f"Load average (1 min) before / after: traced {runs[False][2]:.2f} / {runs[False][3]:.2f}, "
             f"replayed {runs[True][2]:.2f} / {runs[True][3]:.2f}.", "",
             "| frame | pre-filter traced (ms) | replayed | frame traced (ms) | replayed | wall / kernels traced | replayed | frame / MIP's traced | replayed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for res in args.res:
        for f in FILTERS:
            row = [f"{res} {f}"]
            cells = {}
            for freeze in (False, True):
                fr = runs[freeze][0].get((res, f))
                mip = runs[freeze][0].get((res, "mip"))
                if fr is None or mip is None:
                    cells[freeze] = ("-", "-", "-", "-")
                    continue
                cells[freeze] = (f"{1e3 * fr['warm_prefilter_s']:.1f}", f"{1e3 * fr['warm_wall_s']:.1f}",
                                 f"{fr['warm_wall_s'] / fr['warm_kernel_exec_s']:.2f}",
                                 f"{fr['warm_wall_s'] / mip['warm_wall_s']:.2f}")
            for i in range(4):
                row += [cells[False][i], cells[True][i]]
            lines.append("| " + " | ".join(row) + " |")
    write(args.output, "prefilter_builds.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
