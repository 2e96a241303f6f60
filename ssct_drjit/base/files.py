"""Small file helpers shared by the stages: atomic text writes, TOML reads with clear errors."""
from __future__ import annotations

import os
import tomllib
from pathlib import Path

from .errors import SSCTError


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write `text` to `path` via a temporary file in the same folder and a rename: a reader
    (or a killed writer) never sees a half-written file."""
    return write_bytes_atomic(path, text.encode())


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """`write_text_atomic` for bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path)
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def temp_name(path: str | Path) -> Path:
    """A temporary name beside `path`, unique to this process and thread (two writers of one
    file never share one): `.NAME.tmpPID-THREAD`."""
    import threading
    path = Path(path)
    return path.with_name(f".{path.name}.tmp{os.getpid()}-{threading.get_ident()}")


def write_table_atomic(df, parquet: str | Path, csv: str | Path) -> Path:
    """A DataFrame as Parquet and CSV: both written to temporary names first, then renamed, so
    the two differ only between two renames and a failure (a full disk) leaves neither half-written."""
    parquet, csv = Path(parquet), Path(csv)
    tmp_pq, tmp_csv = temp_name(parquet), temp_name(csv)
    try:
        df.to_parquet(tmp_pq, index=False)
        df.to_csv(tmp_csv, index=False)
        os.replace(tmp_pq, parquet)
        os.replace(tmp_csv, csv)
    finally:
        for t in (tmp_pq, tmp_csv):
            if t.exists():
                t.unlink()
    return parquet


def read_toml(path: str | Path, missing: str) -> dict:
    """Parse a TOML file; `missing` completes the error when it does not exist."""
    path = Path(path)
    if not path.is_file():
        raise SSCTError(f"{path}: {missing}")
    try:
        return tomllib.loads(path.read_text())
    except UnicodeDecodeError:
        raise SSCTError(f"{path}: not a text file (TOML is UTF-8 text)") from None
    except tomllib.TOMLDecodeError as e:
        raise SSCTError(f"{path}: not valid TOML ({e})") from None


def write_npz_atomic(path: str | Path, arrays: dict, meta: dict) -> Path:
    """One compressed .npz of `arrays` and a JSON 'meta' array, written atomically."""
    import io
    import json

    import numpy as np
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays, meta=np.frombuffer(
        json.dumps(meta, indent=1, sort_keys=True, default=str).encode(), np.uint8))
    return write_bytes_atomic(path, buf.getvalue())
