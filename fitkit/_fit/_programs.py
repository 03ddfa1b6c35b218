"""Compile once, reuse everywhere: the fit's programs, padded to a few sizes and kept across processes.

Nearly all the time of a one-material fit in a fresh process is spent before any arithmetic:
tracing the Python program into JAX's representation (1–3 s for a fit), lowering it, and XLA's
compilation (3–9 s). Three things remove it:

- **Sample buckets** (:func:`bucket`): a fit's sample count is padded with zero-weight rows
  (which every part of the fit ignores: tests/test_programs.py) to the next of 64, 96, 128, 192,
  256, … (powers of two and their 1.5×), so files of similar size share one program.
- **Exported programs** (:class:`Program`): with the persistent cache on
  (``fitkit.enable_compilation_cache``; the CLI turns it on), each program is traced and lowered
  once and stored with ``jax.export`` (StableHLO, versioned by JAX) under ``programs/`` in the
  cache folder, keyed by the program, the spec, the options, the argument shapes and the JAX and
  fitkit versions. A later process deserializes it instead of tracing.
- **XLA's persistent compilation cache** in the same folder then serves the compiled executable
  for the deserialized module, so a warm process neither traces nor compiles.

Without the persistent cache a Program is a plain ``jax.jit`` of the function (nothing is written).
The files are written by this user's own fitkit (atomic renames) and read back only from the
cache folder the user chose.
"""

from __future__ import annotations

import functools
import hashlib
import threading

import jax
import numpy as np

from .._atomic import write_bytes
from .._cachedir import cache_folder

_BUCKET_BASE = 64


def bucket(n: int) -> int:
    """The padded sample count for n samples: the smallest of 64, 96, 128, 192, 256, … ≥ n."""
    if n <= _BUCKET_BASE:
        return _BUCKET_BASE
    k = int(np.ceil(np.log2(n / _BUCKET_BASE)))
    low = _BUCKET_BASE * 2 ** (k - 1)
    return int(1.5 * low) if 1.5 * low >= n else int(2 * low)


def pad_samples(wi, wo, y, w, n: int | None = None):
    """(wi, wo, y, w) padded along the sample axis (axis −2 of wi/wo/y, −1 of w) to ``bucket(N)`` or ``n``.

    Padding rows point along the normal with value and weight 0: the fit gives them no weight.
    """
    N = np.shape(w)[-1]
    n = bucket(N) if n is None else n
    if n == N:
        return wi, wo, y, w
    pad = n - N
    up = np.zeros(np.shape(wi)[:-2] + (pad, 3), np.asarray(wi).dtype)
    up[..., 2] = 1.0
    wi = np.concatenate([np.asarray(wi), up], axis=-2)
    wo = np.concatenate([np.asarray(wo), up], axis=-2)
    y = np.concatenate([np.asarray(y), np.zeros(np.shape(y)[:-2] + (pad, np.shape(y)[-1]), np.asarray(y).dtype)],
                       axis=-2)
    w = np.concatenate([np.asarray(w), np.zeros(np.shape(w)[:-1] + (pad,), np.asarray(w).dtype)], axis=-1)
    return wi, wo, y, w


@functools.lru_cache(maxsize=None)
def _versions() -> str:
    """JAX's versions and a digest of fitkit's own source: a program exported by other code is never reused
    (a version number alone would not change between two checkouts of a development install)."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    jaxlib = getattr(jax.lib, "__version__", "")
    return f"jax={jax.__version__};jaxlib={jaxlib};fitkit-source={digest.hexdigest()[:16]}"


def _shape_dtype(a):
    """(shape, dtype) of an array argument without copying a device array to the host."""
    if hasattr(a, "shape") and hasattr(a, "dtype"):
        return tuple(a.shape), np.dtype(a.dtype)
    a = np.asarray(a)
    return a.shape, a.dtype


class Program:
    """A pure function of (spec, options, arrays…), compiled once per key and exported across processes."""

    def __init__(self, name: str, fn, *, vmapped: bool = False, n_arrays: int):
        self.name = name
        self.fn = fn
        self.vmapped = vmapped
        self.n_arrays = n_arrays
        self._calls: dict = {}
        self._lock = threading.Lock()

    def _target(self, spec, opts):
        f = functools.partial(self.fn, spec, opts)
        if self.vmapped:
            f = jax.vmap(f)
        return f

    def _key(self, spec, opts, arrays):
        shapes = tuple((shape, str(dtype)) for shape, dtype in map(_shape_dtype, arrays))
        return (self.name, str(spec), repr(opts), shapes, bool(jax.config.jax_enable_x64), jax.default_backend())

    def _load(self, spec, opts, arrays, key):
        folder = cache_folder()
        if folder is None:
            return jax.jit(self._target(spec, opts))
        from jax import export

        digest = hashlib.sha256(repr((key, _versions())).encode()).hexdigest()[:32]
        path = folder / "programs" / f"{self.name}-{digest}.jaxexport"
        if path.is_file():
            try:
                return jax.jit(export.deserialize(bytearray(path.read_bytes())).call)
            except Exception:  # noqa: BLE001 - a stale or damaged entry is rebuilt, never trusted
                pass
        structs = [jax.ShapeDtypeStruct(*_shape_dtype(a)) for a in arrays]
        try:
            exported = export.export(jax.jit(self._target(spec, opts)))(*structs)
            blob = exported.serialize()
        except ValueError:
            # custom calls without a stability guarantee (LAPACK factorisations of optimistix's dogleg,
            # for one) cannot be exported: such a program is traced in every process
            return jax.jit(self._target(spec, opts))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_bytes(path, bytes(blob))
        except OSError:  # a read-only cache folder: work without writing
            pass
        return jax.jit(exported.call)

    def __call__(self, spec, opts, *arrays):
        key = self._key(spec, opts, arrays)
        call = self._calls.get(key)
        if call is None:
            with self._lock:
                call = self._calls.get(key)
                if call is None:
                    call = self._load(spec, opts, arrays, key)
                    self._calls[key] = call
        return call(*arrays)

    def clear(self):
        self._calls.clear()
