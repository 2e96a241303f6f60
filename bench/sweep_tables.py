"""The command line the bench scripts that read a sweep's results table share, and `emit`, how
every bench script prints its tables and writes them with the command that made them."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable


def main(script: str, doc: str, tables: Callable, option: tuple[str, str], argv=None) -> int:
    """`python bench/<script>.py RESULTS [-o MD] [--<option> VALUE]`: print `tables(df, value)`
    of RESULTS/results.parquet and, with -o, write it with the command that made it."""
    import pandas as pd
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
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


def emit(script: str, text: str, output, argv=None) -> None:
    """Print `text`; with `output`, also write it there under the command that made it."""
    cmd = f"python bench/{script}.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(text)
    if output:
        Path(output).write_text(f"`{cmd}`\n\n{text}\n")
