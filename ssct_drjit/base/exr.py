"""Multi-channel EXR files: atomic writes, validated reads, named channels."""
from __future__ import annotations

import functools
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
    os.chmod(tmp, 0o666 & ~_umask())          # mkstemp's 0600 -> what open() gives (0644 under umask 022)
    try:
        try:
            with _quiet_stderr(), OpenEXR.File(header, data) as f:
                f.write(tmp)
        except RuntimeError as e:       # OpenEXR's C++ errors (a full disk among them): the OS's error
            err = _os_error(tmp, path)
            if err is not None:
                raise err from None
            raise SSCTError(f"{path}: cannot write ({' '.join(str(e).split())})") from None
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


@functools.cache
def _umask() -> int:
    """The process's umask, read once (reading it sets it, which is not thread-safe)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _os_error(tmp: str, path: Path) -> OSError | None:
    """The OSError (naming `path`) that a write to its temporary file `tmp` meets now (a full
    or read-only disk), if any: OpenEXR reports it as text only."""
    try:
        with open(tmp, "ab") as f:
            f.write(b"\0" * 65536)
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        return OSError(e.errno, os.strerror(e.errno) if e.errno else str(e), str(path))
    return None


def read_exr(path: str | os.PathLike, size: tuple[int, int] | None = None
             ) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Read every channel of an EXR as separate HxW arrays, plus the header. `size` (W, H): the
    size the caller needs, checked from the header before any pixel is read. The OpenEXR
    library's own messages on stderr are held back; the error names the file."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise SSCTError(f"{path}: no such file")
    not_exr(path)
    try:
        with _quiet_stderr():
            if size is not None:
                with OpenEXR.File(str(path), header_only=True) as f:
                    got = _size(f.header())
                if got is not None and got != tuple(size):
                    raise SSCTError(f"{path}: {got[0]}x{got[1]} (from its header), the frame is "
                                    f"{size[0]}x{size[1]}")
            with OpenEXR.File(str(path), separate_channels=True) as f:
                header = dict(f.header())
                channels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    except SSCTError:
        raise
    except Exception as e:  # noqa: BLE001 - OpenEXR raises RuntimeError with C++ text
        why = " ".join(str(e).split())
        if "0 parts" in why or not why:
            why = "truncated or damaged"
        raise SSCTError(f"{path}: not a readable OpenEXR file ({why})") from None
    return channels, header


_MAGIC = ((b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"), (b"\x89PNG", "PNG"), (b"\xff\xd8\xff", "JPEG"),
          (b"#?RADIANCE", "Radiance HDR"), (b"#?RGBE", "Radiance HDR"), (b"\x93NUMPY", "NumPy .npy"),
          (b"PK\x03\x04", "zip or .npz"))
_HOW = "write it with OpenEXR.File(header, channels).write(path): docs/exchange.md"


def not_exr(path: Path) -> None:
    """SSCTError saying what a file that is not OpenEXR is, from its first bytes (OpenEXR's magic
    number passes): empty, a known other format, or unknown."""
    with open(path, "rb") as f:
        head = f.read(16)
    if head[:4] == b"\x76\x2f\x31\x01":
        return
    if not head:
        raise SSCTError(f"{path}: an empty file (0 bytes), not OpenEXR")
    kind = next((name for magic, name in _MAGIC if head.startswith(magic)), None)
    if kind is None:
        raise SSCTError(f"{path}: not an OpenEXR file (its first bytes are not OpenEXR's magic number; {_HOW})")
    raise SSCTError(f"{path}: a {kind} file, not OpenEXR (imageio may write TIFF under an .exr name; {_HOW})")


def _size(header: dict) -> tuple[int, int] | None:
    """(W, H) of an EXR header's data window, None where it has none."""
    box = header.get("dataWindow")
    if box is None:
        return None
    (x0, y0), (x1, y1) = np.asarray(box[0]).tolist(), np.asarray(box[1]).tolist()
    return int(x1) - int(x0) + 1, int(y1) - int(y0) + 1


class _quiet_stderr:
    """Hold file descriptors 1 and 2 on a temporary file while the C++ library runs (its messages
    and "Warning:" lines, some on stdout, would precede our one-line error), then restore them."""

    def __enter__(self):
        import sys
        import tempfile
        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = (os.dup(1), os.dup(2))
        self.sink = tempfile.TemporaryFile()
        os.dup2(self.sink.fileno(), 1)
        os.dup2(self.sink.fileno(), 2)
        return self

    def __exit__(self, *exc):
        for fd, saved in zip((1, 2), self.saved):
            os.dup2(saved, fd)
            os.close(saved)
        self.sink.close()


def stack(channels: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    """HxWxC array of the named channels (caller checked they exist)."""
    return np.stack([channels[n] for n in names], axis=-1)
