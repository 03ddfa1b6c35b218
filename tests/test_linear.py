"""Everything linear solved exactly (fitkit/_fit/_linear.py): NNLS and the polynomial coefficients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import fitkit
from fitkit._fit._scan import LinearLayout, proxy_weights
from fitkit._fit._data import prepare
from fitkit._fit._linear import nnls, solve_linear

from .helpers import gonio_directions

_nnls = jax.jit(nnls)


def test_nnls_matches_scipy():
    rng = np.random.default_rng(0)
    for trial in range(20):
        m, p = 60, int(rng.integers(1, 9))
        A = rng.normal(size=(m, p)) * rng.uniform(0.1, 10, p)
        b = rng.normal(size=m) + (A @ np.abs(rng.normal(size=p)) if trial % 2 else 0.0)
        ref, _ = scipy.optimize.nnls(A, b)
        x = np.asarray(_nnls(jnp.asarray(A.T @ A), jnp.asarray(A.T @ b)))
        assert np.all(x >= 0)
        f = lambda v: 0.5 * np.sum((A @ v - b) ** 2)  # noqa: E731
        assert f(x) <= f(ref) * (1 + 1e-10) + 1e-12, (trial, f(x), f(ref))
        np.testing.assert_allclose(x, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max(initial=1.0))


def test_nnls_from_a_guessed_support_is_the_same_minimiser():
    """nnls(support=...) starts from the passive-set solution on a guessed positive set (solve_linear passes the
    previous round's): right, wrong, partly right or full, it ends at the minimiser the start from x = 0 finds,
    and its derivative is the same."""
    rng = np.random.default_rng(1)
    warm = jax.jit(lambda G, g, s: nnls(G, g, support=s))
    # the tangents through one compiled program per size (an eager jvp of the solve's loops recompiles them at
    # every trial)
    tangent = jax.jit(lambda G, g, dG, dg, s: jax.jvp(lambda G, g: nnls(G, g, support=s), (G, g), (dG, dg))[1])
    tangent_cold = jax.jit(lambda G, g, dG, dg: jax.jvp(nnls, (G, g), (dG, dg))[1])
    n_right = 0
    for trial in range(20):
        m, p = 60, int(rng.integers(2, 9))
        A = rng.normal(size=(m, p)) * rng.uniform(0.1, 10, p)
        b = rng.normal(size=m) + (A @ np.abs(rng.normal(size=p)) if trial % 2 else 0.0)
        G, g = jnp.asarray(A.T @ A), jnp.asarray(A.T @ b)
        cold = np.asarray(_nnls(G, g))
        right = cold > 0
        n_right += bool(right.any())
        for support in (right, ~right, rng.random(p) < 0.5, np.ones(p, bool)):
            x = np.asarray(warm(G, g, jnp.asarray(support)))
            np.testing.assert_allclose(x, cold, rtol=1e-10, atol=1e-12 * np.abs(cold).max(initial=1.0))
            if np.array_equal(x > 0, right):  # the same positive set: the same passive-set solve, bit for bit
                np.testing.assert_array_equal(x, cold)
        dG, dg = jnp.asarray(rng.normal(size=(p, p))), jnp.asarray(rng.normal(size=p))
        dG = dG + dG.T
        t_cold = tangent_cold(G, g, dG, dg)
        t_warm = tangent(G, g, dG, dg, jnp.asarray(right))
        np.testing.assert_allclose(np.asarray(t_warm), np.asarray(t_cold), rtol=1e-9, atol=1e-12)
    assert n_right >= 10  # most trials have a non-empty positive set to start from


def test_nnls_zero_column_and_all_negative():
    G = jnp.diag(jnp.array([1.0, 0.0, 2.0]))
    x = np.asarray(nnls(G, jnp.array([1.0, 0.0, -1.0])))  # g = Aᵀb is 0 where the column is
    np.testing.assert_allclose(x, [1.0, 0.0, 0.0], atol=1e-9)  # a column that misses every sample: 0
    assert np.all(np.asarray(nnls(jnp.eye(2), jnp.array([-1.0, -2.0]))) == 0)


def _layout(spec, samples, theta):
    data = prepare(samples.wi, samples.wo, samples.values, samples.weights, jnp.float64)
    from fitkit._fit._scan import spec_geometry

    return data, LinearLayout(spec, jnp.asarray(theta), data, spec_geometry(spec, data))


@pytest.mark.parametrize("spec_text", ["poly4", "lambert+poly4", "lambert+ndfpoly3:vcavity"])
def test_fixed_cutoff_coefficients_are_the_global_optimum(spec_text):
    """One channel: scales × coefficients is one convex non-negative least-squares problem in the
    products X = t·b (non-decreasing for polyN); solve_linear must reach scipy's lsq_linear optimum."""
    rng = np.random.default_rng(1)
    wi, wo = gonio_directions(rng, 600, width=0.2)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.GGX(0.2)], np.array([[0.3], [0.2]]))
    s = fitkit.Samples(wi, wo, np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo))))
    spec = fitkit.parse_spec(spec_text)
    poly = [t for t in spec.terms if t.family.linear][0]
    theta = jnp.concatenate([t.init_raw(60.0, jnp.float64) for t in spec.terms])
    data, layout = _layout(spec, s, theta)
    W = proxy_weights("cosine", data)
    coeffs, t, obj = jax.jit(lambda: solve_linear(layout, data.y.T, W, None, iterations=12))()
    # the independent problem: columns β_k (in the increments for polyN) and 1/π for Lambert
    beta_rows, _, monotone = layout.rows[0]
    B = np.asarray(beta_rows).T  # (N, K)
    if monotone:
        B = np.cumsum(B[:, ::-1], axis=1)[:, ::-1]  # X = T v, v ≥ 0
    cols = [B] + ([np.full((B.shape[0], 1), 1 / np.pi)] if len(spec.terms) > 1 else [])
    A = np.concatenate(cols[::-1] if len(cols) > 1 else cols, axis=1)
    sw = np.sqrt(np.asarray(W)[0])
    ref = scipy.optimize.lsq_linear(A * sw[:, None], np.asarray(data.y)[:, 0] * sw, bounds=(0, np.inf),
                                    tol=1e-14, lsmr_tol="auto", max_iter=10_000)
    ref_obj = 0.5 * np.sum((A @ ref.x - np.asarray(data.y)[:, 0]) ** 2 * sw**2)
    assert float(obj) <= ref_obj * (1 + 1e-6) + 1e-14, (float(obj), ref_obj)
    b = np.asarray(coeffs[0])
    assert np.all(b >= -1e-12) and abs(b.max() - 1) < 1e-12
    if monotone:
        assert np.all(np.diff(b) >= -1e-12)
    del poly


def test_several_channels_against_the_per_channel_relaxation():
    """Shared shape, per-channel scales: rank one across channels. The per-channel optimum (each
    channel its own coefficients) is a lower bound; on data whose channels share one lobe the
    block-coordinate solve reaches it."""
    rng = np.random.default_rng(2)
    wi, wo = gonio_directions(rng, 600, width=0.15)
    lobe = fitkit.PolyLobe(fitkit._spec.bernstein_to_power(3) @ np.array([0.0, 0.2, 0.5, 1.0]), 0.93)
    truth = fitkit.Model([fitkit.Lambert(), lobe], np.array([[0.4, 0.2, 0.1], [0.5, 0.3, 0.8]]))
    s = fitkit.Samples(wi, wo, np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo))))
    spec = fitkit.parse_spec("lambert+poly3")
    theta = spec.terms[1].init_raw(300.0, jnp.float64)
    theta = theta.at[-1].set(fitkit._maps.raw_from_cutoff(jnp.asarray(0.93), jnp.float64))
    data, layout = _layout(spec, s, theta)
    W = proxy_weights("l2", data)
    coeffs, t, obj = solve_linear(layout, data.y.T, W, None, iterations=12)
    assert float(obj) < 1e-20 * float(jnp.sum(data.y**2)) + 1e-24
    np.testing.assert_allclose(np.asarray(coeffs[0]), [0.2, 0.5, 1.0], rtol=1e-6)


def test_warm_started_rounds_reach_the_full_linear_solve(monkeypatch):
    """A warm-started solve over a polynomial lobe's cutoff (``_core.fit_warm``, as a capture's texels from
    their neighbours' fits) starts each trial's block-coordinate solve from the start's coefficients moved to
    first order, with ``WARM_ROUNDS`` rounds, and evaluates its solution once more with ``COLD_ROUNDS``.
    Against ``COLD_ROUNDS`` from the start's coefficients at every trial (``warm_rounds=None``), on pairs of
    neighbouring lambert+poly4 texels seen by a capture's 64 configurations (three channels, 1 % noise; each
    texel started from the other's fit): the same loss within 10⁻⁶ relative on most, never more than 10⁻⁴
    above, the total within 10⁻⁵, and the coefficients a valid lobe's (0 = b₀ ≤ … ≤ b₄ = 1)."""
    import data_synth
    from fitkit._fit import _core
    from fitkit._fit._options import fit_options
    from fitkit._maps import bernstein_to_power

    rng = np.random.default_rng(3)
    wi, wo = (jnp.asarray(a) for a in data_synth.capture_rig("dome:lights=8,views=8"))
    ys = []
    for _ in range(16):
        p, cutoff = rng.uniform(1.5, 4.0), rng.uniform(14.0, 32.0)
        weights = np.stack([rng.uniform(0.05, 0.5, 3), rng.uniform(0.02, 0.2, 3)])
        for _ in range(2):  # two neighbours: the same material within a few per cent
            b = (np.arange(5) / 4.0) ** (p * rng.uniform(0.97, 1.03))
            lobe = fitkit.PolyLobe(bernstein_to_power(4) @ b, np.cos(np.radians(cutoff * rng.uniform(0.98, 1.02))))
            f = np.asarray(fitkit.Model([fitkit.Lambert(), lobe], weights * rng.uniform(0.97, 1.03, (2, 3)))(wi, wo))
            ys.append(f * (1.0 + 0.01 * rng.standard_normal(f.shape)))
    y = jnp.asarray(np.stack(ys))
    w = jnp.ones(y.shape[:2])
    spec = fitkit.parse_spec("lambert+poly4")
    opts = fit_options("test", None, {})
    free = jax.jit(jax.vmap(lambda y_, w_: _core.fit_free_core(spec, opts, wi, wo, y_, w_)))(y, w)
    P = free["raw"].shape[-1]
    starts = np.asarray(free["raw"]).reshape(-1, 2, P)[:, ::-1].reshape(-1, 1, P)  # each texel from its neighbour

    def run():
        fn = jax.vmap(lambda y_, w_, s_: _core.fit_warm_core(spec, opts, wi, wo, y_, w_, s_))
        return {k: np.asarray(v) for k, v in jax.jit(fn)(y, w, jnp.asarray(starts)).items()}

    warm = run()
    monkeypatch.setattr(_core, "WARM_ROUNDS", None)
    full = run()
    ratio = warm["loss"] / full["loss"]
    assert np.all(np.isfinite(ratio))
    assert np.mean(np.abs(ratio - 1.0) <= 1e-6) >= 0.75, ratio
    assert ratio.max() <= 1.0 + 1e-4, ratio
    assert warm["loss"].sum() <= full["loss"].sum() * (1.0 + 1e-5)
    for raw in jnp.asarray(warm["raw"][:, :spec.n_shape]):
        b = np.asarray(fitkit._params.naturals_of(spec, raw)[1])[:5]
        assert np.all(np.diff(b) >= -1e-12) and abs(b[0]) <= 1e-12 and abs(b[-1] - 1.0) <= 1e-12, b
