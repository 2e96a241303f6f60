"""A frame's anatomy at 256x192, 512x384 and 1280x720, both filters, beside Mitsuba on the same camera.

    python bench/frame_time.py [--scene spheres] [--res 256x192 512x384 1280x720] [--repeats 5]
                               [-o bench/results]

(the same as `ssct bench`). Writes <out>/frame_time.md (the tables) and frame_time.json
(every number). All figures come from this one run on this machine; see
ssct_drjit/measure/frame_bench.py for what each column measures.
"""
from __future__ import annotations

import sys

import _common  # noqa: F401  (the repository on sys.path)
from ssct_drjit.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
