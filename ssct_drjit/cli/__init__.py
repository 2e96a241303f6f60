"""`ssct`: one command-line entry point with a subcommand per stage. The commands only
translate arguments into calls of the stages and of `pipeline`; the shared flags are in
`args`, generated from the parameter dataclasses."""
from __future__ import annotations

import argparse
import sys

from ..errors import SSCTError


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad flag in one line (exit 2), not the usage block: the CLI's
    error contract ('ssct run: error: argument --res: ... (see ssct run --help)')."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import experiments, external, stages
    p = OneLineParser(
        prog="ssct", description="Screen Space Cone Tracing for glossy reflections, "
        "on Dr.Jit, measured against Mitsuba path tracing.")
    p.add_argument("--variant", default=None,
                   help="Mitsuba variant: llvm_ad_rgb (default) or cuda_ad_rgb on a GPU")
    p.add_argument("--methods", action="append", default=[], metavar="MODULE",
                   help="a tracing method of your own: a module name or .py file declaring it "
                        "(ssct_drjit/trace/methods.py says what; repeatable; sets $SSCT_METHODS for workers)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    stages.add_commands(sub)
    experiments.add_commands(sub)
    external.add_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    import os
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.methods:                  # before any method lookup; Dask workers and subprocesses inherit it
        from ..trace.methods import ENV_VAR
        given = [str(os.path.abspath(m)) if m.endswith(".py") else m for m in args.methods]
        os.environ[ENV_VAR] = ",".join([v for v in os.environ.get(ENV_VAR, "").split(",") if v] + given)
    try:
        return int(args.func(args) or 0)
    except SSCTError as e:
        print(f"ssct: error: {e}", file=sys.stderr)
        return 2
    except (FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError) as e:
        # e.g. -o naming an existing file where a folder is written: one line, no traceback
        print(f"ssct: error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ssct: interrupted (run the same command again to resume)", file=sys.stderr)
        return 130
