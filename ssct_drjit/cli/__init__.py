"""`ssct`: one command-line entry point with a subcommand per stage. The commands only
translate arguments into calls of the stages and of `pipeline`; the shared flags are in
`args`, generated from the parameter dataclasses."""
from __future__ import annotations

import argparse
import sys

from ..base.errors import SSCTError


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad flag in one line (exit 2), not the usage block: the CLI's
    error contract ('ssct run: error: argument --res: ... (see ssct run --help)')."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# what -o names per command: a folder (refused when it is a file) or a file (refused when a folder)
FOLDER_OUTPUTS = ("run", "path", "sweep", "report", "bench", "export", "trace", "reference")
FILE_OUTPUTS = ("gbuffer", "probe")


def _disk_error(e: OSError) -> bool:
    """An error of the file system the user can act on (not a bug): a path of the wrong kind,
    no permission, a read-only or full disk or quota."""
    import errno
    return isinstance(e, (FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError)) or \
        e.errno in (errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.ENAMETOOLONG)


def check_output(command: str, output) -> None:
    """Refuse, before any work, an -o that names a file where a folder is written (or the
    reverse), or that cannot be written (a read-only disk, no permission)."""
    import os
    if output is None:
        return
    if not os.path.exists(output):
        parent = os.path.dirname(os.path.abspath(output))
        while parent and not os.path.exists(parent):
            parent = os.path.dirname(parent)
        if parent and os.path.isdir(parent) and not os.access(parent, os.W_OK | os.X_OK):
            raise SSCTError(f"-o {output}: {parent} is not writable (read-only, or no permission)")
        return
    if os.path.isdir(output) and not os.access(output, os.W_OK | os.X_OK):
        raise SSCTError(f"-o {output}: not writable (read-only, or no permission)")
    if command in FOLDER_OUTPUTS and not os.path.isdir(output):
        raise SSCTError(f"-o {output}: is a file; `ssct {command}` writes a folder")
    if command in FILE_OUTPUTS and os.path.isdir(output):
        raise SSCTError(f"-o {output}: is a folder; `ssct {command}` writes a file")


def build_parser() -> argparse.ArgumentParser:
    from . import experiments, external, stages
    p = OneLineParser(
        prog="ssct", description="Screen Space Cone Tracing for glossy reflections, "
        "on Dr.Jit, measured against Mitsuba path tracing.")
    from ..base.version import __version__
    p.add_argument("--version", action="version", version=f"ssct-eval {__version__}")
    p.add_argument("--variant", default=None,
                   help="Mitsuba variant: llvm_ad_rgb (default) or cuda_ad_rgb on a GPU")
    p.add_argument("--methods", action="append", default=[], metavar="MODULE",
                   help="a tracing method of your own: a module name or .py file declaring it "
                        "(ssct_drjit/trace/methods.py says what; repeatable; sets $SSCT_METHODS for workers)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    stages.add_commands(sub)
    experiments.add_commands(sub)
    external.add_commands(sub)
    p.set_defaults(build_parser=build_parser)      # `ssct docs` writes the CLI reference from it
    return p


def main(argv: list[str] | None = None) -> int:
    import os
    from ..base.timing import stacks_on_signal
    stacks_on_signal()
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.methods:                  # before any method lookup; Dask workers and subprocesses inherit it
        from ..trace.methods import ENV_VAR
        given = [str(os.path.abspath(m)) if m.endswith(".py") else m for m in args.methods]
        os.environ[ENV_VAR] = ",".join([v for v in os.environ.get(ENV_VAR, "").split(",") if v] + given)
    try:
        check_output(args.command, getattr(args, "output", None))
        rc = int(args.func(args) or 0)
        sys.stdout.flush()              # a closed pipe shows here, inside the handler below
        return rc
    except SSCTError as e:
        print(f"ssct: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # `ssct budget --json | head`: the reader left; say nothing more (and not at exit either)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:
        if not _disk_error(e):
            raise
        # -o naming a file where a folder is written, a read-only or full disk: one line
        print(f"ssct: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ssct: interrupted (run the same command again to resume)", file=sys.stderr)
        return 130
