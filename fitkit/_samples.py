"""Measured or synthetic BRDF samples: directions, values per channel, weights."""

from __future__ import annotations

import dataclasses
from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._validate import validate_method


@dataclasses.dataclass(frozen=True)
class Provenance:
    """Where a set of samples came from (kept with the samples, never traced).

    Attributes
    ----------
    source : str
        File path or a short description (``"synthetic:plastic"``).
    units : str
        Units of the values; fitkit works in 1/sr (BRDF, no cosine factor).
    n_negative : int
        Count of negative values met at construction (see ``negative`` policy).
    n_dropped : int
        Rows removed by the ``negative="drop"`` or ``invalid="drop"`` policies.
    notes : tuple[str, ...]
        Free-form remarks from readers (illuminant, observer, scale factors...).
    """

    source: str = "<memory>"
    units: str = "1/sr"
    n_negative: int = 0
    n_dropped: int = 0
    notes: tuple[str, ...] = ()


_NEGATIVE_POLICIES = ("clamp", "drop", "error", "keep")
_INVALID_POLICIES = ("error", "drop")
_UNIT_TOLERANCE = 1e-3


def _fail(source: str, field: str, expected: str, found: str) -> ValueError:
    return ValueError(f"{source}: field '{field}': expected {expected}, found {found}")


class Samples(eqx.Module):
    """BRDF samples in the local shading frame.

    Parameters
    ----------
    wi, wo : array (N, 3)
        Unit incident and outgoing directions, z = surface normal, both pointing away
        from the surface. Directions whose length is within 1e-3 of one are
        renormalised; others are an error.
    values : array (N,) or (N, C)
        BRDF values in 1/sr (no cosine factor), C channels (1, 3 or spectral bands).
    weights : array (N,), optional
        Non-negative per-sample weights (for example 1/σ²). Default: ones.
    channels : sequence of str, optional
        Channel names (``("r", "g", "b")``, wavelengths...). Default: ``c0, c1, ...``.
    negative : {"clamp", "drop", "error", "keep"}
        Policy for negative values, which real measurements contain after dark
        subtraction. ``"clamp"`` (default) sets them to zero, ``"drop"`` removes the
        whole row, ``"error"`` raises, ``"keep"`` leaves them (losses then see them).
        The count is kept in ``provenance.n_negative`` either way.
    invalid : {"error", "drop"}
        Policy for non-finite values and directions below the horizon: raise naming
        the first bad row (default), or drop the rows and count them.
    source : str
        Name used in error messages and kept in ``provenance``.

    Notes
    -----
    Validation runs once, here, on concrete arrays; inside ``jit`` a ``Samples`` is a
    plain pytree of arrays.
    """

    wi: Float[Array, "*batch n 3"]
    wo: Float[Array, "*batch n 3"]
    values: Float[Array, "*batch n channels"]
    weights: Float[Array, "*batch n"]
    channels: tuple[str, ...] = eqx.field(static=True)
    provenance: Provenance = eqx.field(static=True)

    def __init__(
        self,
        wi,
        wo,
        values,
        weights=None,
        *,
        channels=None,
        negative: Literal["clamp", "drop", "error", "keep"] = "clamp",
        invalid: Literal["error", "drop"] = "error",
        source: str = "<memory>",
        notes: tuple[str, ...] = (),
        dtype=None,
    ):
        validate_method(negative, _NEGATIVE_POLICIES, "Samples", "negative")
        validate_method(invalid, _INVALID_POLICIES, "Samples", "invalid")
        wi = np.asarray(wi, dtype=np.float64)
        wo = np.asarray(wo, dtype=np.float64)
        values = np.asarray(values, dtype=np.float64)
        if values.ndim == 1:
            values = values[:, None]
        for name, arr in (("wi", wi), ("wo", wo)):
            if arr.ndim != 2 or arr.shape[-1] != 3:
                raise _fail(source, name, "an array of shape (N, 3)", f"shape {arr.shape}")
        if values.ndim != 2:
            raise _fail(source, "values", "an array of shape (N,) or (N, C)", f"shape {values.shape}")
        n = values.shape[0]
        if n == 0:
            raise _fail(source, "values", "at least one sample", "none")
        if wi.shape[0] != n or wo.shape[0] != n:
            raise _fail(
                source, "wi/wo", f"{n} rows to match values",
                f"wi {wi.shape[0]} rows, wo {wo.shape[0]} rows",
            )
        if weights is None:
            weights = np.ones(n)
        else:
            weights = np.asarray(weights, dtype=np.float64).reshape(-1)
            if weights.shape[0] != n:
                raise _fail(source, "weights", f"{n} entries", f"{weights.shape[0]}")
            bad = ~np.isfinite(weights) | (weights < 0)
            if bad.any():
                raise _fail(source, "weights", "finite non-negative numbers",
                            f"{weights[np.argmax(bad)]} at row {int(np.argmax(bad))}")
        if channels is None:
            channels = tuple(f"c{k}" for k in range(values.shape[1]))
        channels = tuple(str(c) for c in channels)
        if len(channels) != values.shape[1]:
            raise _fail(source, "channels", f"{values.shape[1]} names", f"{len(channels)}")

        keep = np.ones(n, dtype=bool)
        # Non-finite entries and directions below the horizon.
        finite = np.isfinite(values).all(axis=1) & np.isfinite(wi).all(axis=1) & np.isfinite(wo).all(axis=1)
        if not finite.all():
            if invalid == "error":
                row = int(np.argmin(finite))
                raise _fail(source, "values", "finite numbers", f"a non-finite value at row {row}")
            keep &= finite
        with np.errstate(invalid="ignore"):
            norm_i = np.linalg.norm(wi, axis=1)
            norm_o = np.linalg.norm(wo, axis=1)
        for name, norm in (("wi", norm_i), ("wo", norm_o)):
            off = keep & (np.abs(norm - 1.0) > _UNIT_TOLERANCE)
            if off.any():
                row = int(np.argmax(off))
                raise _fail(source, name, "unit vectors", f"length {norm[row]:.6g} at row {row}")
        with np.errstate(invalid="ignore", divide="ignore"):
            wi = wi / norm_i[:, None]
            wo = wo / norm_o[:, None]
        below = keep & ((wi[:, 2] <= 0) | (wo[:, 2] <= 0))
        if below.any():
            if invalid == "error":
                row = int(np.argmax(below))
                raise _fail(source, "wi/wo", "directions above the horizon (z > 0)",
                            f"wi.z={wi[row, 2]:.6g}, wo.z={wo[row, 2]:.6g} at row {row}")
            keep &= ~below
        negative_rows = keep & (values < 0).any(axis=1)
        n_negative = int((values[keep] < 0).sum())
        if n_negative:
            if negative == "error":
                row = int(np.argmax(negative_rows))
                raise _fail(source, "values", "non-negative BRDF values",
                            f"{values[row].min():.6g} at row {row}")
            if negative == "drop":
                keep &= ~negative_rows
            elif negative == "clamp":
                values = np.maximum(values, 0.0)
        n_dropped = int(n - keep.sum())
        if not keep.any():
            raise _fail(source, "values", "at least one valid sample", f"all {n} rows rejected")
        wi, wo, values, weights = wi[keep], wo[keep], values[keep], weights[keep]
        if not np.any(weights > 0):
            raise _fail(source, "weights", "at least one positive weight", "all zero")

        dtype = jnp.float64 if dtype is None else dtype
        self.wi = jnp.asarray(wi, dtype=dtype)
        self.wo = jnp.asarray(wo, dtype=dtype)
        self.values = jnp.asarray(values, dtype=dtype)
        self.weights = jnp.asarray(weights, dtype=dtype)
        self.channels = channels
        self.provenance = Provenance(
            source=source, n_negative=n_negative, n_dropped=n_dropped, notes=tuple(notes)
        )

    @classmethod
    def from_angles(
        cls, theta_i, phi_i, theta_o, phi_o, values, weights=None, *, degrees: bool = False, **kwargs
    ) -> "Samples":
        """Samples from spherical angles (θ from the normal, φ azimuth).

        Angles are in radians unless ``degrees=True``. Other keywords as for
        :class:`Samples`.
        """
        angles = [np.asarray(a, dtype=np.float64) for a in (theta_i, phi_i, theta_o, phi_o)]
        if degrees:
            angles = [np.deg2rad(a) for a in angles]
        ti, pi_, to, po = np.broadcast_arrays(*angles)

        def vec(t, p):
            return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)

        return cls(vec(ti, pi_), vec(to, po), values, weights, **kwargs)

    @classmethod
    def stack(cls, samples) -> "Samples":
        """Samples with a leading batch axis (B, N, ...) from a list; see ``_stack_samples``."""
        return _stack_samples(cls, samples)

    @property
    def n_samples(self) -> int:
        return self.values.shape[-2]

    @property
    def n_channels(self) -> int:
        return self.values.shape[-1]

    def angles(self, degrees: bool = False):
        """(θi, φi, θo, φo) as NumPy arrays."""
        wi = np.asarray(self.wi)
        wo = np.asarray(self.wo)
        out = []
        for w in (wi, wo):
            out.append(np.arccos(np.clip(w[..., 2], -1.0, 1.0)))
            out.append(np.arctan2(w[..., 1], w[..., 0]))
        out = [out[0], out[1], out[2], out[3]]
        return tuple(np.rad2deg(a) for a in out) if degrees else tuple(out)

    def subset(self, mask) -> "Samples":
        """The samples where ``mask`` (a boolean array over samples) is true."""
        mask = np.asarray(mask, dtype=bool)
        return Samples(
            np.asarray(self.wi)[mask], np.asarray(self.wo)[mask], np.asarray(self.values)[mask],
            np.asarray(self.weights)[mask], channels=self.channels, negative="keep",
            source=self.provenance.source, notes=self.provenance.notes,
            dtype=self.values.dtype,
        )


def _stack_samples(cls, samples) -> "Samples":
    """One Samples with a leading batch axis from a list of Samples (same channels).

    Shorter elements are padded to the longest with zero-weight rows (directions along
    the normal, value 0), which every loss ignores. Validation already ran on each
    element; provenance is the first element's, with a note of the batch size.
    """
    samples = list(samples)
    if not samples:
        raise ValueError("Samples.stack(samples=...) must hold at least one Samples")
    for k, s in enumerate(samples):
        if not isinstance(s, cls):
            raise TypeError(f"Samples.stack(samples[{k}]=...) must be a Samples, got {type(s).__name__}")
        if s.values.ndim != 2:
            raise ValueError(f"Samples.stack(samples[{k}]=...) is already batched (shape {s.values.shape})")
        if s.channels != samples[0].channels:
            raise ValueError(f"Samples.stack(samples[{k}]=...): channels {s.channels} differ from "
                             f"samples[0]'s {samples[0].channels}")
    n = max(s.n_samples for s in samples)
    dtype = samples[0].values.dtype

    def pad(a, fill, width):
        a = np.asarray(a, dtype=np.float64)
        extra = np.zeros((n - a.shape[0],) + a.shape[1:]) if width else np.zeros(n - a.shape[0])
        if fill is not None:
            extra[...] = fill
        return np.concatenate([a, extra])

    up = np.array([0.0, 0.0, 1.0])
    wi = np.stack([pad(s.wi, up, True) for s in samples])
    wo = np.stack([pad(s.wo, up, True) for s in samples])
    values = np.stack([pad(s.values, None, True) for s in samples])
    weights = np.stack([pad(s.weights, None, False) for s in samples])
    first = samples[0]
    prov = dataclasses.replace(first.provenance, notes=first.provenance.notes + (f"stacked batch of {len(samples)}",))
    # Validation already ran per element: fill the fields directly, as a pytree unflatten would.
    out = object.__new__(cls)
    for name, value in (("wi", wi), ("wo", wo), ("values", values), ("weights", weights)):
        object.__setattr__(out, name, jnp.asarray(value, dtype=dtype))
    object.__setattr__(out, "channels", first.channels)
    object.__setattr__(out, "provenance", prov)
    return out
