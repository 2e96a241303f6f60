"""What the bench scripts share: the repository and bench/ on sys.path (done once, on import), a
parser with their common flags, the command that made a result, the header line naming the CPU,
the cores and the load around the run, and how a result is printed and written.

    from _common import ROOT, emit, header, parser     # bench/ is on sys.path when a script runs

Timing itself is the package's harness, `ssct_drjit.base.timing` (wall, kernels, host = wall -
kernels; first and warm calls; interleaved rounds; medians).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
RESULTS = BENCH / "results"
for _p in (BENCH, ROOT):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

_UNSET = object()


def parser(doc: str, *, paragraph: bool = False, res=None, repeats: int | None = None,
           output=_UNSET, output_type=None) -> argparse.ArgumentParser:
    """An ArgumentParser described by `doc`'s first line (`paragraph`: its first paragraph), with
    the common flags asked for: `--res WxH` (default `res`, a (W, H) tuple), `--repeats N`, and
    `-o/--output` (default `output`, converted by `output_type`, e.g. Path)."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0] if paragraph else doc.splitlines()[0])
    if res is not None:
        from ssct_drjit.cli.args import add_res
        add_res(ap, tuple(res))
    if repeats is not None:
        ap.add_argument("--repeats", type=int, default=repeats)
    if output is not _UNSET:
        ap.add_argument("-o", "--output", type=output_type, default=output)
    return ap


def command(script: str, argv=None) -> str:
    """'python bench/SCRIPT.py ARGS' of this run (argv, else the process's arguments)."""
    args = list(argv if argv is not None else sys.argv[1:])
    return f"python bench/{script}.py" + (" " + " ".join(args) if args else "")


def cpu() -> str:
    """The CPU's model name (`preflight.cpu_model`)."""
    from ssct_drjit.preflight import cpu_model
    return cpu_model()


def simd_cpu() -> str:
    """'znver1, 8 lanes per SIMD packet': the CPU Dr.Jit's LLVM backend compiles for, its width."""
    from ssct_drjit.base.llvm_target import current
    name, _, width = current()
    return f"{name}, {width} lanes per SIMD packet"


def header(script: str, argv, before: float, after: float | str | None = None, *, simd: bool = False,
           cmd: str | None = None, cores: str = "") -> str:
    """A result's first line: '`python bench/S.py ARGS`: CPU, N cores; load average before B,
    after A (1 min)'; with `simd`, LLVM's CPU and lanes after a ';' (`simd_cpu`). `cmd` replaces
    the command; `cores` follows the core count."""
    from ssct_drjit.base.timing import load_header
    return load_header(cmd or command(script, argv), simd_cpu() if simd else cpu(), before, after,
                       sep=";" if simd else ":", cores=cores)


def emit(script: str, text: str, output, argv=None) -> None:
    """Print `text`; with `output`, also write it there under the command that made it."""
    print(text)
    if output:
        Path(output).write_text(f"`{command(script, argv)}`\n\n{text}\n")


def write(folder, name: str, text: str) -> Path:
    """Write `text` to FOLDER/NAME (the folder made), print it, return the path."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    (out / name).write_text(text)
    print(text.rstrip("\n"))
    return out / name
