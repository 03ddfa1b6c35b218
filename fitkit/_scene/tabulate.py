"""Measured samples as a BRDF: a regular table in isotropic coordinates, filled by inverse-distance weighting.

The samples are reduced by isotropy (θi, θo, φd = |φi − φo|) or taken in Rusinkiewicz's half/difference
angles (θh, θd, φd), each sample also counting as (wo, wi) by reciprocity, interpolated by inverse-distance
weighting (Shepard 1968) onto a regular table in a metric that is smooth at the pole, and looked up
trilinearly (:class:`TabulatedBRDF`, jit-safe). A table node is *covered* when a sample lies within a radius
of it. The reference render of :func:`fitkit.render_sphere_from_samples` is made from such a table.

References
----------
Shepard, D. (1968). A two-dimensional interpolation function for irregularly-spaced data.
Rusinkiewicz, S. (1998). A new change of variables for efficient BRDF representation.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._geometry import half_diff_angles, half_diff_dirs, reduced_angles
from .._validate import validate_method
from .colour import _channels_of, rgb_matrix_for, rgb_view

# -- tabulated (measured) BRDF ------------------------------------------------------------


def _features(ti, to, pd):
    """Chord-metric embedding of an isotropic configuration (wo rotated to φo = 0)."""
    return np.stack([np.sin(ti) * np.cos(pd), np.sin(ti) * np.sin(pd), np.cos(ti), np.sin(to), np.cos(to)], axis=-1)


#: Weight of the warped halfway coordinate u = √(θh / 90°) in the half/difference metric
#: (u spans [0, 1], θd spans [0, π/2]): chosen by the held-out error of
#: benchmarks/reference_error.py.
_HALF_WEIGHT = 8.0


def _half_features(u, td, pd):
    """Euclidean embedding of (u = √(θh/90°), θd, φd ∈ [0, π/2]), continuous where φd is undefined.

    φd is meaningless at θh = 0 and at θd = 0 (Rusinkiewicz 1998, §3): it enters through a
    disc of radius ρ = u sin θd at angle 2φd (mirror-folded, so 2φd ∈ [0, π]).
    """
    rho = u * np.sin(td)
    return np.stack([_HALF_WEIGHT * u, td, rho * np.cos(2.0 * pd), rho * np.sin(2.0 * pd)], axis=-1)


def _grid_coords(param, wi, wo, xp):
    """Fractional table coordinates in [0, 1]³ of (wi, wo) for a table parametrisation."""
    if param == "angles":
        ti, to, pd = reduced_angles(wi, wo, xp)
        return ti / (math.pi / 2), to / (math.pi / 2), pd / math.pi
    th, td, pd = half_diff_angles(wi, wo, xp)
    return xp.sqrt(xp.clip(th / (math.pi / 2), 0.0, 1.0)), td / (math.pi / 2), pd / (math.pi / 2)


class TabulatedBRDF(eqx.Module):
    """A BRDF tabulated on a regular grid of isotropic coordinates, looked up trilinearly (jit-safe).

    ``param="angles"``: ``values`` (T, T, P, C) over θi, θo ∈ [0, π/2] and φd = |φi − φo| ∈
    [0, π]. ``param="halfdiff"``: over u = √(θh / 90°) ∈ [0, 1] (the square-root warp of
    Matusik et al. 2003, which puts nodes near the specular peak), θd ∈ [0, π/2] and
    φd ∈ [0, π/2] (Rusinkiewicz 1998; reciprocity and mirror symmetry folded). ``covered``
    (T, T, P) is 1 where a measured sample lies within the coverage radius of the node.
    Build one from samples with :func:`tabulate_samples`. Zero below the horizon.
    """

    values: object
    covered: object
    channels: tuple = eqx.field(static=True)
    param: str = eqx.field(static=True, default="angles")
    #: Optional smooth trend (a callable (wi, wo) → (..., C) in the table's channels): the table
    #: then holds the samples' residuals from it and a lookup returns max(trend + residual, 0).
    trend: object = None

    def _lookup(self, grid, wi, wo):
        gi, go, gp = _grid_coords(self.param, wi, wo, jnp)
        T1, T2, P = grid.shape[0], grid.shape[1], grid.shape[2]
        fi = jnp.clip(gi * (T1 - 1), 0.0, T1 - 1.0)
        fo = jnp.clip(go * (T2 - 1), 0.0, T2 - 1.0)
        fp = jnp.clip(gp * (P - 1), 0.0, P - 1.0)
        i0 = jnp.clip(jnp.floor(fi).astype(jnp.int32), 0, T1 - 2)
        j0 = jnp.clip(jnp.floor(fo).astype(jnp.int32), 0, T2 - 2)
        k0 = jnp.clip(jnp.floor(fp).astype(jnp.int32), 0, P - 2)
        a, b, c = fi - i0, fo - j0, fp - k0
        extra = grid.ndim - 3
        out = 0.0
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    wgt = (a if di else 1 - a) * (b if dj else 1 - b) * (c if dk else 1 - c)
                    val = grid[i0 + di, j0 + dj, k0 + dk]
                    out = out + jnp.reshape(wgt, wgt.shape + (1,) * extra) * val
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        return jnp.where(jnp.reshape(above, above.shape + (1,) * extra), out, 0.0)

    def __call__(self, wi, wo):
        out = self._lookup(jnp.asarray(self.values), wi, wo)
        if self.trend is None:
            return out
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        total = jnp.maximum(out + self.trend(wi, wo), 0.0)
        return jnp.where(above[..., None], total, 0.0)

    def coverage(self, wi, wo):
        """Interpolated coverage in [0, 1] at (wi, wo)."""
        return self._lookup(jnp.asarray(self.covered), wi, wo)


def _idw(feat, data, q, neighbours, log):
    """Shepard (1968) inverse-distance weights 1/(d² + 10⁻⁶) over the nearest ``neighbours``.

    ``log``: average log(v + ε) and exponentiate (a weighted geometric mean), ε = 10⁻³ × the
    channel's mean |value|: a peak sample no longer lifts its far neighbours linearly.
    Returns (values (Q, C), distance to the nearest sample (Q,)).
    """
    from scipy.spatial import cKDTree

    k = int(min(neighbours, feat.shape[0]))
    dist, idx = cKDTree(feat).query(q, k=k)
    dist, idx = dist.reshape(len(q), k), idx.reshape(len(q), k)
    w = 1.0 / (dist**2 + 1e-6)
    w = w / np.sum(w, axis=1, keepdims=True)
    if not log:
        return np.einsum("qk,qkc->qc", w, data[idx]), dist[:, 0]
    eps = 1e-3 * np.maximum(np.mean(np.abs(data), axis=0), 1e-30)
    lg = np.log(np.clip(data, 0.0, None) + eps)
    return np.exp(np.einsum("qk,qkc->qc", w, lg[idx])) - eps, dist[:, 0]


def _default_radius(feat_one):
    """Twice the median spacing between distinct configurations, clipped to [0.03, 0.35].

    Configurations that coincide in the isotropic (θi, θo, |φi − φo|) embedding count once:
    a grid symmetric in azimuth (an RGL table holds φ and −φ) would otherwise have every
    sample a twin at distance 0, and the radius would fall to its floor for dense data.
    """
    from scipy.spatial import cKDTree

    distinct = np.unique(np.round(feat_one, 6), axis=0)  # a twin differs by float32 rounding (~1e-9)
    if len(distinct) < 2:
        return 0.35
    d, _ = cKDTree(distinct).query(distinct, k=2)
    return float(np.clip(2.0 * np.median(d[:, 1]), 0.03, 0.35))


def _tabulate_angles(wi, wo, vals, T, P, neighbours, radius, log):
    """IDW onto (θi, θo, φd) in the chord metric; reciprocity by doubling the samples."""
    ti, to, pd = reduced_angles(wi, wo, np)
    feat = np.concatenate([_features(ti, to, pd), _features(to, ti, pd)])
    data = np.concatenate([vals, vals])
    if radius is None:
        radius = _default_radius(_features(ti, to, pd))
    gt = np.linspace(0.0, math.pi / 2, T)
    gp = np.linspace(0.0, math.pi, P)
    GI, GO, GP = np.meshgrid(gt, gt, gp, indexing="ij")
    table, d0 = _idw(feat, data, _features(GI.ravel(), GO.ravel(), GP.ravel()), neighbours, log)
    covered = (d0 <= radius).astype(float).reshape(T, T, P)
    table = table.reshape(T, T, P, -1)
    # The chord metric is not exactly symmetric under wi ↔ wo: make the table reciprocal.
    table = 0.5 * (table + table.transpose(1, 0, 2, 3))
    covered = np.maximum(covered, covered.transpose(1, 0, 2))
    return table, covered, "angles"


def _tabulate_halfdiff(wi, wo, vals, T, P, neighbours, radius, log):
    """IDW onto (√θh, θd, φd) (Rusinkiewicz 1998); reciprocity is built into the coordinates."""
    th, td, pd = half_diff_angles(wi, wo, np)
    feat = _half_features(np.sqrt(np.clip(th / (math.pi / 2), 0.0, 1.0)), td, pd)
    gu = np.linspace(0.0, 1.0, T)
    gd = np.linspace(0.0, math.pi / 2, T)
    gp = np.linspace(0.0, math.pi / 2, P)
    GU, GD, GP = np.meshgrid(gu, gd, gp, indexing="ij")
    GU, GD, GP = GU.ravel(), GD.ravel(), GP.ravel()
    table, _ = _idw(feat, vals, _half_features(GU, GD, GP), neighbours, log)
    # Coverage in the (θi, θo, φd) chord metric, as for "idw": a property of the data, the
    # same pixels whatever the interpolant. Nodes below the horizon are not covered.
    ti, to, pdr = reduced_angles(wi, wo, np)
    feat_c = np.concatenate([_features(ti, to, pdr), _features(to, ti, pdr)])
    if radius is None:
        radius = _default_radius(_features(ti, to, pdr))
    nwi, nwo = half_diff_dirs(GU**2 * (math.pi / 2), GD, GP)
    nti, nto, npd = reduced_angles(nwi, nwo, np)
    _, d0 = _idw(feat_c, np.zeros((len(feat_c), 1)), _features(nti, nto, npd), 1, False)
    covered = (d0 <= radius) & (nwi[:, 2] > 0) & (nwo[:, 2] > 0)
    return table.reshape(T, T, P, -1), covered.astype(float).reshape(T, T, P), "halfdiff"


#: Reference interpolants by name (:func:`tabulate_samples`): the table's parametrisation and
#: whether inverse-distance weighting averages values or their logarithms.
TABULATION_METHODS = {
    "idw": lambda *a: _tabulate_angles(*a, log=False),
    "idw_log": lambda *a: _tabulate_angles(*a, log=True),
    "halfdiff": lambda *a: _tabulate_halfdiff(*a, log=False),
    "halfdiff_log": lambda *a: _tabulate_halfdiff(*a, log=True),
}

#: The default of :func:`tabulate_samples` (chosen by benchmarks/reference_error.py).
DEFAULT_TABULATION = "halfdiff"


# one compiled evaluation per BRDF structure and sample shape (a fresh lambda per call would recompile)
_evaluate = eqx.filter_jit(lambda brdf, wi, wo: brdf(wi, wo))


def tabulate_samples(samples, *, resolution=(46, 61), neighbours: int = 8, radius: float | None = None,
                     rgb: bool = True, method: str | None = None, trend=None) -> TabulatedBRDF:
    """Interpolate samples onto a table of isotropic coordinates (NumPy/SciPy; once, outside jit).

    Parameters
    ----------
    samples : fitkit.Samples
    resolution : (int, int)
        Nodes along the first two axes (θi and θo over [0°, 90°], or u = √(θh/90°) and θd)
        and along φd (over [0°, 180°], or [0°, 90°] for the half/difference table).
    neighbours : int
        Inverse-distance weighting over this many nearest samples, weights 1/(d² + ε²)
        with ε = 10⁻³ (Shepard 1968), in the metric of the method.
    radius : float, optional
        Coverage radius (in the method's metric; ≈ radians). Default: 2 × the median
        distance of a sample to its nearest other sample, clipped to [0.03, 0.35].
    rgb : bool
        Convert spectral or grey values to linear sRGB first (linear interpolation
        commutes with conversion after the lookup; the log methods interpolate the RGB).
    method : str, optional
        One of :data:`TABULATION_METHODS` (default :data:`DEFAULT_TABULATION`):
        ``"idw"`` — (θi, θo, φd) table, chord metric, reciprocity by doubling the samples;
        ``"idw_log"`` — the same averaging log(value + ε);
        ``"halfdiff"`` — (√θh, θd, φd) table and metric (Rusinkiewicz 1998), where a
        specular peak is a function of θh mostly, so samples at other θi inform it;
        ``"halfdiff_log"`` — the same averaging log(value + ε).
        docs/report.md reports the held-out error of each.
    trend : fitkit.Model, optional
        A smooth model fitted to the same samples ("regression kriging": trend plus
        interpolated residual, e.g. Hengl et al. 2007). The table then interpolates the
        residuals y − trend, and a lookup returns max(trend + residual, 0): it still passes
        through the samples, and between sparse samples of a sharp peak it follows the trend's
        shape instead of averaging the peak into its neighbours. docs/select.md measures it.
    """
    method = DEFAULT_TABULATION if method is None else method
    validate_method(method, TABULATION_METHODS, "tabulate_samples", "method")
    T, P = (int(r) for r in resolution)
    if T < 2 or P < 2:
        raise ValueError(f"tabulate_samples(resolution={resolution!r}) needs at least 2 nodes per axis")
    wi, wo = np.asarray(samples.wi, float), np.asarray(samples.wo, float)
    vals = np.asarray(samples.values, float)
    channels = tuple(samples.channels)
    if rgb:
        m = rgb_matrix_for(channels, owner="render_sphere_from_samples")
        if m is not None:
            vals, channels = vals @ m, ("r", "g", "b")
    trend_rgb = None
    if trend is not None:
        if method.endswith("_log"):
            raise ValueError(f"tabulate_samples(method={method!r}, trend=...): residuals from a trend can be "
                             "negative; use a linear method (idw or halfdiff) with a trend")
        trend_rgb = rgb_view(trend) if rgb else trend
        if not rgb and len(_channels_of(trend)) != vals.shape[-1]:
            raise ValueError(f"tabulate_samples(trend=...): the trend has channels {_channels_of(trend)}, "
                             f"the samples {tuple(samples.channels)}")
        vals = vals - np.asarray(_evaluate(trend_rgb, jnp.asarray(wi), jnp.asarray(wo)), float)
    table, covered, param = TABULATION_METHODS[method](wi, wo, vals, T, P, neighbours, radius)
    dtype = jnp.result_type(float)
    return TabulatedBRDF(jnp.asarray(table, dtype), jnp.asarray(covered, dtype), channels, param, trend_rgb)


