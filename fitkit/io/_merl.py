"""MERL isotropic BRDF tables (.binary), Matusik, Pfister, Brand & McMillan (2003).

Layout (little-endian), as read by MERL's reference ``BRDFRead.cpp``:

- three int32: dims = 90, 90, 180 (θh, θd, φd bins);
- three float64 planes R, G, B of 90·90·180 values each, C order, φd fastest:
  ``cell = φd_index + 180·(θd_index + 90·θh_index)``;
- value (1/sr) = stored × scale, scale = 1/1500, 1.15/1500, 1.66/1500 for R, G, B;
- bins: θh index = ⌊90·√(θh/(π/2))⌋ (non-linear, dense near the specular peak),
  θd index = ⌊θd/(π/2)·90⌋, φd index = ⌊φd/π·180⌋ with φd folded to [0, π)
  (reciprocity); negative cells are unmeasured.

(θh, φh, θd, φd) are Rusinkiewicz's (1998) half/difference angles: h = (wi+wo)/|wi+wo|,
d = R_y(−θh) R_z(−φh) wi.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib

import numpy as np

from .._atomic import write_bytes
from .._lobes import AbstractLobe
from .._model import Model
from .._samples import Samples
from ._errors import FormatError

__all__ = ["MerlTable", "merl_cell_directions", "merl_cell_index", "read_merl", "read_merl_table", "write_merl"]

DIMS = (90, 90, 180)
N_CELLS = DIMS[0] * DIMS[1] * DIMS[2]
SCALE = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
HEADER_BYTES = 12
FILE_BYTES = HEADER_BYTES + 3 * N_CELLS * 8
_PLANES = ("R", "G", "B")


@dataclasses.dataclass(frozen=True, eq=False)
class MerlTable:
    """A MERL table as stored in the file.

    Attributes
    ----------
    stored : ndarray (3, 90, 90, 180) float64
        The raw planes (R, G, B) indexed [channel, θh, θd, φd]; negative = unmeasured.
        Writing a ``MerlTable`` and reading it back is bit-exact.
    """

    stored: np.ndarray

    def __post_init__(self):
        stored = np.asarray(self.stored, dtype=np.float64)
        if stored.shape != (3,) + DIMS:
            raise ValueError(f"MerlTable(stored=...) must have shape {(3,) + DIMS}, got {stored.shape}")
        object.__setattr__(self, "stored", stored)

    @property
    def values(self) -> np.ndarray:
        """BRDF values (1/sr) = stored × scale, same shape; unmeasured cells stay negative."""
        return self.stored * SCALE[:, None, None, None]

    @classmethod
    def from_values(cls, values) -> "MerlTable":
        """From BRDF values (3, 90, 90, 180) in 1/sr: stored = value / scale.

        Reading back multiplies by the scale again: equal to the input within one ulp
        (the scales are not powers of two, so not always bit-exact).
        """
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (3,) + DIMS:
            raise ValueError(f"MerlTable.from_values(values=...) must have shape {(3,) + DIMS}, got {values.shape}")
        return cls(values / SCALE[:, None, None, None])


def _cell_centres():
    i = np.arange(DIMS[0], dtype=np.float64)
    j = np.arange(DIMS[1], dtype=np.float64)
    k = np.arange(DIMS[2], dtype=np.float64)
    theta_h = ((i + 0.5) / DIMS[0]) ** 2 * (np.pi / 2)  # inverse of index = 90·√(θh/(π/2))
    theta_d = (j + 0.5) * (np.pi / 2) / DIMS[1]
    phi_d = (k + 0.5) * np.pi / DIMS[2]
    return np.meshgrid(theta_h, theta_d, phi_d, indexing="ij")


def merl_cell_directions():
    """Directions at the centres of the MERL cells (in index space), φh = 0.

    Returns
    -------
    wi, wo : ndarray (90, 90, 180, 3)
        Unit vectors, z-up, pointing away from the surface, from the inverse of
        Rusinkiewicz's change of variables: wi = R_y(θh) d, wo = 2(wi·h)h − wi.
    above : ndarray (90, 90, 180) bool
        Both directions strictly above the horizon.
    """
    th, td, pd = _cell_centres()
    d = np.stack([np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)], axis=-1)
    c, s = np.cos(th), np.sin(th)
    wi = np.stack([d[..., 0] * c + d[..., 2] * s, d[..., 1], -d[..., 0] * s + d[..., 2] * c], axis=-1)
    h = np.stack([s, np.zeros_like(s), c], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    return wi, wo, above


def merl_cell_index(wi, wo):
    """Flat MERL cell index of direction pairs, as MERL's ``lookup_brdf_val``.

    Parameters
    ----------
    wi, wo : array (N, 3)

    Returns
    -------
    ndarray (N,) int64 in [0, 90·90·180).
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    theta_h = np.arccos(np.clip(h[..., 2], -1.0, 1.0))
    phi_h = np.arctan2(h[..., 1], h[..., 0])
    # d = R_y(-θh) R_z(-φh) wi
    cp, sp = np.cos(phi_h), np.sin(phi_h)
    x = wi[..., 0] * cp + wi[..., 1] * sp
    y = -wi[..., 0] * sp + wi[..., 1] * cp
    z = wi[..., 2]
    ct, st = np.cos(theta_h), np.sin(theta_h)
    dx = x * ct - z * st
    dz = x * st + z * ct
    theta_d = np.arccos(np.clip(dz, -1.0, 1.0))
    phi_d = np.arctan2(y, dx)
    phi_d = np.where(phi_d < 0, phi_d + np.pi, phi_d)
    ih = np.where(theta_h <= 0, 0, np.sqrt(np.maximum(theta_h, 0) / (np.pi / 2) * DIMS[0] * DIMS[0]))
    ih = np.clip(ih.astype(np.int64), 0, DIMS[0] - 1)
    jd = np.clip((theta_d / (np.pi / 2) * DIMS[1]).astype(np.int64), 0, DIMS[1] - 1)
    kd = np.clip((phi_d / np.pi * DIMS[2]).astype(np.int64), 0, DIMS[2] - 1)
    return kd + DIMS[2] * (jd + DIMS[1] * ih)


def read_merl_table(path) -> MerlTable:
    """Read the raw planes of a MERL .binary file, validating it before allocating.

    Raises
    ------
    FormatError (a ValueError)
        With the byte offset: a header shorter than 12 bytes, dims other than
        (90, 90, 180), a file size other than 12 + 3·8·90·90·180 = 34 992 012 bytes
        (truncated, or trailing bytes), a non-finite stored value.
    """
    path = pathlib.Path(path)
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(HEADER_BYTES)
        if len(head) < HEADER_BYTES:
            raise FormatError(path, "byte offset 0", "a 12-byte header of three int32 dims (90, 90, 180)",
                              f"a {size}-byte file", hint="truncated")
        dims = tuple(int(v) for v in np.frombuffer(head, dtype="<i4"))
        if dims != DIMS:
            raise FormatError(path, "byte offset 0", f"dims {DIMS} (int32, little-endian: θh, θd, φd)",
                              f"dims {dims}")
        if size != FILE_BYTES:
            if size < FILE_BYTES:
                plane = (size - HEADER_BYTES) // (8 * N_CELLS)
                where = f"byte offset {size} (end of file, inside plane {_PLANES[plane]})"
                found = f"{size} bytes (truncated)"
            else:
                where = f"byte offset {FILE_BYTES}"
                found = f"{size} bytes ({size - FILE_BYTES} trailing bytes)"
            raise FormatError(path, where, f"{FILE_BYTES} bytes (12-byte header + 3 float64 planes of "
                              f"{N_CELLS} cells)", found)
        raw = fh.read(FILE_BYTES - HEADER_BYTES)
    if len(raw) != FILE_BYTES - HEADER_BYTES:  # the file changed under us
        raise FormatError(path, f"byte offset {HEADER_BYTES + len(raw)}", f"{FILE_BYTES} bytes", "a shorter read")
    stored = np.frombuffer(raw, dtype="<f8").astype(np.float64)
    bad = ~np.isfinite(stored)
    if bad.any():
        k = int(np.argmax(bad))
        raise FormatError(path, f"byte offset {HEADER_BYTES + 8 * k} (plane {_PLANES[k // N_CELLS]}, "
                          f"cell {k % N_CELLS})", "a finite float64", repr(float(stored[k])))
    return MerlTable(stored.reshape((3,) + DIMS))


def read_merl(path, *, subsample=None, seed: int = 0) -> Samples:
    """Read a MERL .binary file into RGB samples at the cell centres.

    Parameters
    ----------
    path : path-like
    subsample : None, int or slice
        ``None``: every measured cell above the horizon (about 1.1 million).
        An int n: n cells drawn without replacement, uniformly at random with ``seed``,
        returned in file order (all cells if n exceeds their count).
        A slice (``slice(None, None, 7)``): a regular step over the measured cells in
        file order.
    seed : int
        Seed of ``numpy.random.default_rng`` for an int ``subsample``.

    Returns
    -------
    Samples
        Channels ``r, g, b`` (values = stored × scale, 1/sr), directions at the cell
        centres (:func:`merl_cell_directions`), unit weights. Cells with any negative
        stored value (unmeasured) and cells whose centre is below the horizon are
        dropped; the counts are in ``provenance.notes``.
    """
    table = read_merl_table(path)
    wi, wo, above = merl_cell_directions()
    stored = table.stored.reshape(3, -1)
    measured = np.all(stored >= 0, axis=0)
    keep = measured & above.reshape(-1)
    cells = np.flatnonzero(keep)
    n_all = cells.size
    if n_all == 0:
        raise FormatError(path, f"byte offset {HEADER_BYTES}", "at least one measured cell (non-negative values)",
                          "none")
    how = "all measured cells"
    if subsample is not None:
        if isinstance(subsample, slice):
            cells = cells[subsample]
            how = f"cells[{subsample.start}:{subsample.stop}:{subsample.step}] of the measured cells"
        elif isinstance(subsample, (int, np.integer)) and not isinstance(subsample, bool) and subsample >= 1:
            if subsample < n_all:
                rng = np.random.default_rng(seed)
                cells = np.sort(rng.choice(cells, size=int(subsample), replace=False))
            how = f"{cells.size} cells drawn at random (seed {seed})"
        else:
            raise ValueError(f"read_merl(subsample={subsample!r}) must be None, a positive int (a count) "
                             "or a slice (a step)")
        if cells.size == 0:
            raise ValueError(f"read_merl(subsample={subsample!r}) selects no cells of {path}")
    values = (stored[:, cells] * SCALE[:, None]).T
    notes = (
        "format: MERL binary (Matusik et al. 2003), isotropic, 90×90×180 cells (θh, θd, φd)",
        "scale: r = stored×1/1500, g = stored×1.15/1500, b = stored×1.66/1500; units 1/sr, no cosine factor",
        f"cells: {int(measured.sum())} measured of {N_CELLS}; {int((~measured).sum())} unmeasured (negative) "
        f"dropped; {int((measured & ~above.reshape(-1)).sum())} with centres below the horizon dropped",
        f"directions: cell centres in index space, φh = 0; subsample: {how}",
    )
    return Samples(wi.reshape(-1, 3)[cells], wo.reshape(-1, 3)[cells], values, channels=("r", "g", "b"),
                   negative="keep", source=str(path), notes=notes)


def _evaluate(brdf, wi, wo, chunk=1 << 17):
    import jax
    import jax.numpy as jnp

    if isinstance(brdf, (Model, AbstractLobe)):  # one-sample functions: batch with vmap
        brdf = jax.jit(jax.vmap(brdf))
    out = []
    for start in range(0, wi.shape[0], chunk):
        a = jnp.asarray(wi[start:start + chunk])
        b = jnp.asarray(wo[start:start + chunk])
        out.append(np.asarray(brdf(a, b), dtype=np.float64))
    vals = np.concatenate(out, axis=0)
    if vals.ndim == 1:
        vals = vals[:, None]
    if vals.ndim != 2 or vals.shape[0] != wi.shape[0] or vals.shape[1] not in (1, 3):
        raise ValueError(f"write_merl(brdf=...) must return (N,), (N, 1) or (N, 3) values for N direction pairs; "
                         f"got shape {vals.shape} for N = {wi.shape[0]}")
    return np.broadcast_to(vals, (vals.shape[0], 3))


def write_merl(path, brdf) -> pathlib.Path:
    """Write a MERL .binary file (atomically).

    Parameters
    ----------
    path : path-like
    brdf : MerlTable, ndarray, Samples, fitkit Model or lobe, or callable
        - :class:`MerlTable`: its stored planes, bit-exact.
        - ndarray (3, 90, 90, 180): BRDF values in 1/sr (see ``MerlTable.from_values``).
        - :class:`fitkit.Samples` with 3 channels: each sample goes to its cell
          (:func:`merl_cell_index`); two samples in one cell are an error; cells without
          a sample are written as unmeasured (−1).
        - a Model / lobe / callable ``f(wi, wo)`` taking (N, 3) arrays and returning
          (N,), (N, 1) or (N, 3) (fitkit Models and lobes are vmapped): evaluated at the cell centres
          (:func:`merl_cell_directions`), so :func:`read_merl` gives back exactly those
          values (to one ulp of the scale round trip). Cells with a centre below the
          horizon are written as unmeasured (−1). Evaluated in float64 when JAX's x64
          mode is on, else float32.
    """
    if isinstance(brdf, MerlTable):
        table = brdf
    elif isinstance(brdf, np.ndarray):
        table = MerlTable.from_values(brdf)
    elif isinstance(brdf, Samples):
        if brdf.n_channels != 3:
            raise ValueError(f"write_merl: MERL files hold r, g, b; the samples have {brdf.n_channels} channels")
        cells = merl_cell_index(np.asarray(brdf.wi), np.asarray(brdf.wo))
        order = np.argsort(cells, kind="stable")
        dup = np.flatnonzero(np.diff(cells[order]) == 0)
        if dup.size:
            a, b = order[dup[0]], order[dup[0] + 1]
            raise ValueError(f"write_merl: samples {a} and {b} of {brdf.provenance.source} fall in the same MERL "
                             f"cell {cells[a]}; expected at most one sample per cell")
        stored = np.full((3, N_CELLS), -1.0)
        stored[:, cells] = np.asarray(brdf.values, dtype=np.float64).T / SCALE[:, None]
        table = MerlTable(stored.reshape((3,) + DIMS))
    elif callable(brdf):
        wi, wo, above = merl_cell_directions()
        flat = above.reshape(-1)
        vals = _evaluate(brdf, wi.reshape(-1, 3)[flat], wo.reshape(-1, 3)[flat])
        bad = ~np.isfinite(vals) | (vals < 0)
        if bad.any():
            r = int(np.argmax(bad.any(axis=1)))
            raise ValueError(f"write_merl(brdf=...) must give finite non-negative values; got {vals[r]} at "
                             f"wi={wi.reshape(-1, 3)[flat][r]}, wo={wo.reshape(-1, 3)[flat][r]}")
        stored = np.full((3, N_CELLS), -1.0)
        stored[:, flat] = vals.T / SCALE[:, None]
        table = MerlTable(stored.reshape((3,) + DIMS))
    else:
        raise TypeError(f"write_merl(brdf=...) must be a MerlTable, an ndarray {(3,) + DIMS}, Samples, a fitkit "
                        f"Model/lobe or a callable; got {type(brdf).__name__}")
    data = np.asarray(DIMS, dtype="<i4").tobytes() + np.ascontiguousarray(table.stored, dtype="<f8").tobytes()
    return write_bytes(path, data)
