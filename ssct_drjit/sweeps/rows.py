"""Row files and the table: which configurations still run (`plan`), one row file per
configuration written atomically (`write_rows`), the Parquet + CSV table rebuilt from them."""
from __future__ import annotations

import json
import os
from pathlib import Path
from ..reference import status as reference_status
from ..base.errors import SSCTError
from ..base.files import write_table_atomic, write_text_atomic

from .axes import sort_columns
from .config import Config, QUALITY_KEYS, Sweep


def plan(sweep: Sweep, outdir, limit: int | None = None) -> list[tuple[Config, bool]]:
    """The configurations without a row file, in config order (at most `limit`), each with
    whether it is the first of its group here (the one charged with the frame's times)."""
    done = {p.stem for p in (Path(outdir) / "rows").glob("*.json")}
    todo = [c for c in sweep.configs if c.config_id not in done]
    if limit is not None:
        todo = todo[:max(0, int(limit))]
    seen, out = set(), []
    for c in todo:
        out.append((c, c.group not in seen))
        seen.add(c.group)
    return out


def write_rows(outdir, c: Config, output) -> Path:
    """One configuration's files, then its rows as one file written atomically, last: a resumed
    sweep skips a configuration with a row file, and one without it is run again in full."""
    from ..base.files import write_bytes_atomic
    for name, data in output.files.items():
        write_bytes_atomic(Path(outdir) / name, data)
    return write_text_atomic(Path(outdir) / "rows" / f"{c.config_id}.json",
                             json.dumps(output.rows, default=_json_default))


def prepare_outdir(sweep: Sweep, outdir) -> Path:
    """The results folder with its rows/ folder and a copy of the sweep's config (config.toml)."""
    out = Path(outdir)
    (out / "rows").mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.toml", sweep.path.read_text())
    return out


def _json_default(o):
    import numpy as np
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return str(o)


def current_names(df):
    """`df` with every TraceParams value spelt by an alias (`aliases` in its field's metadata, e.g.
    march 'seed') replaced by its current name: old rows and new ones group together."""
    from ..trace.params import TraceParams
    for k, f in TraceParams.__dataclass_fields__.items():
        aliases = f.metadata.get("aliases")
        if aliases and k in df:
            df[k] = df[k].replace(aliases)
    return df


def build_table(outdir: str | Path, sweep: Sweep | None = None):
    """results.parquet and results.csv from the row files (atomic writes). Returns the path."""
    import pandas as pd
    out = Path(outdir)
    frames = []
    for p in sorted((out / "rows").glob("*.json")):
        frames.append(pd.DataFrame(json.loads(p.read_text())))
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if not df.empty:       # rows older than the reference's convergence columns: unknown (<NA>)
        df = current_names(reference_status.with_columns(df))
    if sweep is not None and not df.empty:   # only this config's configurations
        df = df[df["config_id"].isin({c.config_id for c in sweep.configs})]
    if not df.empty:
        order = [k for k in (*sort_columns(), *QUALITY_KEYS, "metric", "mask") if k in df]
        df = df.sort_values(order, kind="stable", na_position="first").reset_index(drop=True)
    return write_table_atomic(df, out / "results.parquet", out / "results.csv")


LOCK = ".sweep.lock"


class FolderLock:
    """One sweep per results folder at a time: `<outdir>/.sweep.lock`, created exclusively,
    names its holder (host, pid, start, command). A second sweep refuses with one line; a lock
    whose holder is gone (same host, no such process) is taken over."""

    def __init__(self, outdir):
        self.path = Path(outdir) / LOCK
        self.held = False

    def __enter__(self):
        import socket
        import sys
        import time
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"host": socket.gethostname(), "pid": os.getpid(),
              "started": time.strftime("%Y-%m-%d %H:%M:%S"), "command": " ".join(sys.argv[:1] + sys.argv[1:6])}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder is not None and self._gone(holder, me["host"]):
                    self.path.unlink(missing_ok=True)      # its holder died: take it over
                    continue
                if holder is None:                # being written this instant, or unreadable
                    time.sleep(0.2)
                    holder = self._holder() or {}
                raise SSCTError(f"{self.path.parent}: another sweep is writing this folder (pid "
                                f"{holder.get('pid', '?')} on {holder.get('host', '?')}, since "
                                f"{holder.get('started', '?')}); wait for it, or delete {self.path} "
                                "if that process is gone") from None
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(me))
            self.held = True
            return self
        raise SSCTError(f"{self.path}: cannot take the folder's lock")

    def _holder(self) -> dict | None:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None

    @staticmethod
    def _gone(holder: dict, host: str) -> bool:
        if holder.get("host") != host:
            return False              # another machine's: it cannot be checked from here
        try:
            pid = int(holder.get("pid", 0))
            if pid <= 0:
                return False
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except (PermissionError, ValueError, OverflowError):
            return False
        return False

    def __exit__(self, *exc):
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def status(sweep: Sweep, outdir) -> tuple[int, int]:
    """(configurations with a row file in `outdir`, configurations of the sweep)."""
    done = {p.stem for p in (Path(outdir) / "rows").glob("*.json")}
    return sum(c.config_id in done for c in sweep.configs), len(sweep.configs)
