"""The Dr.Jit types the tracer computes with, per precision ('float32' | 'float64').

Mitsuba's pip wheels have only single-precision variants, so the tracer does not take its
types from `mi` alone: `jit_types(precision)` returns a small namespace

    Float, Vector2f, Vector3f   floating point, 1 / 2 / 3 components, in `precision`
    UInt32, Int32, Bool         index and mask types (the same for both precisions)
    numpy                       the matching numpy dtype (np.float32 / np.float64)
    precision                   the name

float32: exactly the types the tracer used before the namespace existed (`mi.Float`,
`mi.Vector3f`, ...). `mi.Vector3f` is a Mitsuba class, not `drjit.llvm.ad.Array3f`, so
they are taken from `mi` and float32 results stay bitwise what they were.
float64: the active variant's Dr.Jit backend module (`drjit.llvm.ad` for llvm_*,
`drjit.cuda.ad` for cuda_*; `drjit.llvm` / `drjit.cuda` for the non-AD variants):
Float64, Array2f64, Array3f64 and the same UInt / Int / Bool.
"""
from __future__ import annotations

import importlib
from types import SimpleNamespace

import numpy as np

from .errors import SSCTError

PRECISIONS = ("float32", "float64")


def check_precision(precision, what: str = "precision") -> str:
    """Return `precision` if it is one of PRECISIONS, else raise SSCTError naming `what`."""
    if precision not in PRECISIONS:
        raise SSCTError(f"{what}: must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return precision


def backend_module(variant: str):
    """The Dr.Jit array module of a Mitsuba variant name (llvm_ad_rgb -> drjit.llvm.ad)."""
    backend = variant.split("_")[0]
    if backend not in ("llvm", "cuda"):
        raise SSCTError(f"variant '{variant}': no Dr.Jit JIT backend (llvm or cuda) to trace with")
    ad = "_ad_" in f"_{variant}_"
    return importlib.import_module(f"drjit.{backend}.ad" if ad else f"drjit.{backend}")


_CACHE: dict[tuple[str, str], SimpleNamespace] = {}


def jit_types(precision: str = "float32") -> SimpleNamespace:
    """The namespace of Dr.Jit types for `precision` under the active variant (see module doc)."""
    from . import variant
    fast = _CACHE.get((variant.active_variant(), precision))
    if fast is not None:                # the per-call path: the variant is set, the types made
        return fast
    check_precision(precision)
    from .variant import use_variant
    mi = use_variant()
    key = (mi.variant(), precision)
    if key not in _CACHE:
        if precision == "float32":
            ns = SimpleNamespace(Float=mi.Float, Vector2f=mi.Vector2f, Vector3f=mi.Vector3f,
                                 UInt32=mi.UInt32, Int32=mi.Int32, Bool=mi.Bool)
        else:
            m = backend_module(mi.variant())
            ns = SimpleNamespace(Float=m.Float64, Vector2f=m.Array2f64, Vector3f=m.Array3f64,
                                 UInt32=m.UInt, Int32=m.Int, Bool=m.Bool)
        ns.precision = precision
        ns.numpy = np.dtype(precision).type
        _CACHE[key] = ns
    return _CACHE[key]


def upload(dtype, a: np.ndarray, np_dtype=None):
    """A numpy array, flattened (C order), as a Dr.Jit array of `dtype`, from 64-byte aligned
    memory: mapped as it is when it already is contiguous, of `np_dtype` and aligned, else
    copied once (strides and dtype conversion in the same pass) into an aligned buffer.

    Dr.Jit maps numpy buffers, and the LLVM backend specialises its vector loads on their
    alignment (`align 64` or `align 1`), which depends on numpy's allocator: without this
    the kernels reading an upload would get another hash, and compile again, now and then."""
    a = np.asarray(a)
    np_dtype = np.dtype(np_dtype or a.dtype)
    if a.flags.c_contiguous and a.dtype == np_dtype and a.ctypes.data % 64 == 0:
        return dtype(a.reshape(-1))
    item = np_dtype.itemsize
    buf = np.empty(a.size + 64 // item, dtype=np_dtype)
    off = (-buf.ctypes.data % 64) // item
    view = buf[off:off + a.size]
    np.copyto(view.reshape(a.shape), a, casting="unsafe")
    return dtype(view)
