"""Content keys and the cache layout: the one owner of both.

A key is `digest(payload)`: the sha256 of the payload's canonical JSON (sorted keys), where the
payload declares everything an artefact depends on (scene content hash, overrides, camera,
parameters, versions, and through `code_hash` the code its values depend on). `CACHED` holds
one record per artefact kept on disk: its folder under the cache root, its files, the package
modules whose code is part of its key. `location` and `is_cached` are the layout.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]      # ssct_drjit/


def digest(payload, length: int | None = None) -> str:
    """Hex sha256 of `payload` as canonical JSON (sorted keys; a value JSON cannot hold as its
    str), the first `length` digits when given."""
    h = hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()
    return h if length is None else h[:length]


def code_hash(sources: tuple[str, ...]) -> str:
    """Hash of the package modules `sources` (paths relative to ssct_drjit/): what an artefact's
    values depend on beside its payload; a change to any of them makes new keys."""
    h = hashlib.sha256()
    for name in sources:
        h.update(name.encode() + b"\0" + (PACKAGE / name).read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Cached:
    """One kind of cached artefact: `folder` under the cache root ('' = the root), `files` it
    consists of ('{key}' is replaced by its key), whether each key gets a folder of its own
    (`key[:2]/key/<files>`, else `key[:2]/<files>`), and `code`, the modules in its key."""
    name: str
    folder: str
    files: tuple[str, ...]
    own_folder: bool
    code: tuple[str, ...]

    def key(self, payload: dict) -> str:
        """The artefact's key: `payload` with the hash of its code."""
        return digest({**payload, "code": code_hash(self.code)})


CACHED: dict[str, Cached] = {c.name: c for c in [
    # the glossy reference: its integrator, batches and storage, lobes, GBuffer rays and camera
    Cached("reference", "", ("reference.json", "reference.exr"), True,
           ("reference/params.py", "reference/batches.py", "reference/render.py", "reference/storage.py",
            "reference/integrator.py", "optics/lobes.py", "gbuffer/buffer.py", "gbuffer/render.py",
            "gbuffer/camera.py", "base/exr.py")),
    # the reflection probe: rendered with the reference's integrator (`probe.bake.render_probe`)
    Cached("probe", "probes", ("{key}.exr",), False,
           ("probe/bake.py", "probe/equirect.py", "reference/integrator.py", "optics/lobes.py", "gbuffer/camera.py",
            "base/exr.py")),
]}


def default_root() -> Path:
    """The cache root: $SSCT_CACHE_DIR, else ~/.cache/ssct-eval/references."""
    env = os.environ.get("SSCT_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "ssct-eval" / "references"


def location(kind: str, key: str, root: str | Path | None = None) -> Path:
    """The folder an artefact's files lie in (`CACHED[kind]`'s layout)."""
    c = CACHED[kind]
    base = Path(root or default_root()) / c.folder / key[:2]
    return base / key if c.own_folder else base


def files(kind: str, key: str, root: str | Path | None = None) -> list[Path]:
    """The paths of an artefact's files."""
    where = location(kind, key, root)
    return [where / f.format(key=key) for f in CACHED[kind].files]


def is_cached(kind: str, key: str, root: str | Path | None = None) -> bool:
    """Every file of the artefact is there (a reader still checks what it reads)."""
    return all(p.is_file() for p in files(kind, key, root))


def warn_uncached(where: Path, error: Exception, what: str) -> None:
    """One stderr line where the cache cannot take an artefact (a full or read-only disk, no
    permission): the run goes on with it, uncached."""
    import sys
    why = error.strerror if isinstance(error, OSError) and error.strerror else " ".join(str(error).split())
    print(f"ssct: warning: {what} cache {where}: {why}; this {what} is used but not cached", file=sys.stderr)
