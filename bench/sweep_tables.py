"""The command line the bench scripts that read a sweep's results table share (`main`), and
`emit` (bench/_common.py: how a bench script prints its tables and writes them with the
command that made them)."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable

from _common import emit, parser  # noqa: F401  (emit: its old home)


def main(script: str, doc: str, tables: Callable, option: tuple[str, str], argv=None) -> int:
    """`python bench/<script>.py RESULTS [-o MD] [--<option> VALUE]`: print `tables(df, value)`
    of RESULTS/results.parquet and, with -o, write it with the command that made it."""
    import pandas as pd
    ap = parser(doc)
    ap.add_argument("results", help="the sweep's output folder (results.parquet)")
    ap.add_argument("-o", "--output", help="also write the tables to this Markdown file")
    ap.add_argument(f"--{option[0]}", default=option[1])
    args = ap.parse_args(argv)
    pq = Path(args.results) / "results.parquet"
    if not pq.is_file():
        print(f"{script}: {pq}: no results table (run the sweep first)", file=sys.stderr)
        return 2
    emit(script, tables(pd.read_parquet(pq), getattr(args, option[0])), args.output, argv)
    return 0
