"""Multi-channel EXR files: atomic writes, validated reads, named channels."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import SSCTError


def write_exr(path: str | os.PathLike, channels: dict[str, np.ndarray],
              attributes: dict[str, str] | None = None) -> Path:
    """Write `channels` (name -> HxW array) to `path` via a temporary file and a rename.

    float16 arrays stay half, everything else is written as float32. String
    `attributes` go into the header. A failure leaves no file at `path`.
    """
    import OpenEXR

    path = Path(path)
    if not channels:
        raise SSCTError(f"{path}: no channels to write")
    shapes = {np.shape(a) for a in channels.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise SSCTError(f"{path}: channels must all be 2-D of one shape, got {sorted(shapes)}")
    data = {}
    for name, a in channels.items():
        a = np.asarray(a)
        a = a if a.dtype == np.float16 else a.astype(np.float32)
        data[name] = np.ascontiguousarray(a)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (attributes or {}).items():
        header[k] = str(v)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp.exr", dir=path.parent)
    os.close(fd)
    try:
        with OpenEXR.File(header, data) as f:
            f.write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_exr(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Read every channel of an EXR as separate HxW arrays, plus the header."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise SSCTError(f"{path}: no such file")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            header = dict(f.header())
            channels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    except Exception as e:  # noqa: BLE001 - OpenEXR raises RuntimeError with C++ text
        raise SSCTError(f"{path}: not a readable OpenEXR file ({e})") from None
    return channels, header


def stack(channels: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    """HxWxC array of the named channels (caller checked they exist)."""
    return np.stack([channels[n] for n in names], axis=-1)
