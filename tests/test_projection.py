"""Variable projection (fitkit/_fit/_projection.py) and the solver changes it came with."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import fitkit
from fitkit._fit._data import masked_quantile
from fitkit._fit._projection import loss_weights, project_scales

from .test_fit import RHO, synth




_project = jax.jit(project_scales, static_argnums=3)


class TestProjectScales:
    @pytest.mark.parametrize("beta,shared_weight", [(None, True), (1.0 - 1e-9, False), (0.3, True), (0.3, False)])
    def test_matches_a_general_qp_solver(self, beta, shared_weight):
        """The active-set enumeration is the global optimum: never above SLSQP's, always feasible."""
        rng = np.random.default_rng(7)
        for _ in range(12):
            N, L, C = 40, int(rng.integers(1, 4)), 3
            psi = rng.uniform(0, 1, (N, L)) ** rng.uniform(0.5, 3, (L,))
            y = rng.normal(0.3, 0.5, (N, C))
            W = rng.uniform(0.1, 1, (N, 1 if shared_weight else C))
            t = np.asarray(_project(jnp.asarray(psi.T), jnp.asarray(y.T), jnp.asarray(W.T), beta))  # samples last
            assert t.shape == (L, C)
            assert np.all(t >= 0) and (beta is None or np.all(t.sum(0) <= beta + 1e-12))
            for c in range(C):
                w = W[:, 0 if shared_weight else c]

                def f(x, c=c, w=w):
                    return 0.5 * np.sum(w * (psi @ x - y[:, c]) ** 2)

                cons = [] if beta is None else [{"type": "ineq", "fun": lambda x: beta - np.sum(x)}]
                ref = scipy.optimize.minimize(f, np.full(L, 0.01), bounds=[(0, None)] * L, constraints=cons,
                                              method="SLSQP", options=dict(ftol=1e-14, maxiter=500))
                assert f(t[:, c]) <= ref.fun + 1e-8 * (1 + abs(ref.fun))

    def test_unconstrained_interior_is_least_squares(self):
        rng = np.random.default_rng(1)
        psi = rng.uniform(0.1, 1, (30, 2))
        t_true = np.array([[0.2, 0.1], [0.3, 0.05]])
        y = psi @ t_true
        t = np.asarray(project_scales(jnp.asarray(psi.T), jnp.asarray(y.T), jnp.ones((1, 30)), 1.0 - 1e-9))
        np.testing.assert_allclose(t, t_true, rtol=1e-9, atol=1e-12)

    def test_budget_binds(self):
        # data twice as bright as the budget allows: the scales sum to β exactly
        psi = np.ones((10, 2))
        y = np.full((10, 1), 2.0)
        t = np.asarray(project_scales(jnp.asarray(psi.T), jnp.asarray(y.T), jnp.ones((1, 10)), 0.5))
        assert t.sum() == pytest.approx(0.5, abs=1e-12) and np.all(t >= 0)

    def test_lobe_missing_every_sample_gets_zero(self):
        psi = np.stack([np.ones(10), np.zeros(10)], -1)
        y = np.full((10, 1), 0.3)
        t = np.asarray(project_scales(jnp.asarray(psi.T), jnp.asarray(y.T), jnp.ones((1, 10)), 1.0 - 1e-9))
        assert np.all(np.isfinite(t)) and t[1, 0] == 0.0 and t[0, 0] == pytest.approx(0.3, rel=1e-9)

    def test_gradient_is_finite(self):
        rng = np.random.default_rng(3)
        psi0 = rng.uniform(0.1, 1, (20, 2))
        y = rng.uniform(0, 1, (20, 3))

        def g(a):
            t = project_scales(jnp.asarray(psi0.T) * a, jnp.asarray(y.T), jnp.ones((1, 20)), 0.4)
            return jnp.sum(t**2)

        assert np.isfinite(float(jax.grad(g)(1.3)))


def test_loss_weights_shared_and_per_channel():
    y = jnp.array([[1.0, 2.0], [3.0, 4.0]])
    w = jnp.array([1.0, 0.5])
    cos_i = jnp.array([0.5, 1.0])
    delta = jnp.array([0.0, 0.0])
    assert loss_weights("l2", y, cos_i, w, delta).shape == (1, 2)  # (Cw, N): samples last
    np.testing.assert_allclose(loss_weights("cosine", y, cos_i, w, delta)[0], [0.25, 0.5])
    np.testing.assert_allclose(loss_weights("relative", y, cos_i, w, delta), [[1.0, 0.5 / 9], [0.25, 0.5 / 16]])
    with pytest.raises(ValueError, match="l2, cosine, relative"):
        loss_weights("cbrt", y, cos_i, w, delta)


class TestMaskedQuantile:
    def test_reference_values(self):
        rng = np.random.default_rng(1)
        y = rng.lognormal(size=(500, 3))
        valid = rng.uniform(size=500) < 0.8
        q = np.asarray(masked_quantile(jnp.asarray(y), jnp.asarray(valid), 0.1))
        ref = np.quantile(y[valid], 0.1, axis=0, method="inverted_cdf")
        # 20 bisections: within 2⁻²⁰ of the range (a starting point, not a statistic)
        np.testing.assert_allclose(q, ref, rtol=0, atol=(y.max() - y.min()) * 2.0**-19)
        q = np.asarray(masked_quantile(jnp.asarray(y), jnp.asarray(valid), 0.1, iterations=30))
        np.testing.assert_allclose(q, ref, rtol=0, atol=(y.max() - y.min()) * 2.0**-29)

    def test_no_valid_row_is_nan(self):
        q = masked_quantile(jnp.ones((4, 2)), jnp.zeros(4, bool), 0.1)
        assert np.all(np.isnan(np.asarray(q)))


class TestScalesOption:
    def test_projected_and_joint_reach_the_same_fit(self):
        rng = np.random.default_rng(5)
        s = synth(rng, fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(60.0)], np.stack([RHO, [0.1, 0.1, 0.1]])),
                  width=0.15)
        a = fitkit.fit("lambert+blinn", s, scales="projected")
        b = fitkit.fit("lambert+blinn", s, scales="joint")
        assert a.loss == pytest.approx(b.loss, rel=1e-8)
        np.testing.assert_allclose(a.natural, b.natural, rtol=1e-5)
        np.testing.assert_allclose(a.stderr, b.stderr, rtol=1e-3)
        assert a.iterations <= b.iterations

    def test_lambert_alone_has_nothing_to_iterate(self):
        rng = np.random.default_rng(6)
        s = synth(rng, fitkit.Model([fitkit.Lambert()], RHO[None]), width=0.15)
        r = fitkit.fit("lambert", s, scales="projected")
        assert r.iterations == 0 and r.converged
        np.testing.assert_allclose(np.asarray(r.model.weights[0]) * math.pi, RHO * math.pi, rtol=0.02)

    def test_projected_needs_a_linear_loss(self):
        s = synth(np.random.default_rng(0), fitkit.Model([fitkit.Lambert()], RHO[None]), width=0.15)
        with pytest.raises(ValueError, match="scales='projected'.*cbrt"):
            fitkit.fit("lambert+blinn", s, loss="cbrt", scales="projected")
        with pytest.raises(ValueError, match="scales='guess'"):
            fitkit.fit("lambert+blinn", s, scales="guess")

    def test_float32_batch_reaches_the_float64_optimum(self):
        """Regression: a float32 Gram summed by a fused reduction stopped a vmapped fit 2 % off in n."""
        rng = np.random.default_rng(9)
        truth = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(100.0)], np.stack([RHO, [0.1, 0.08, 0.06]]))
        s = synth(rng, truth, width=0.15)
        r64 = fitkit.fit_batch("lambert+blinn", [s])
        r32 = fitkit.fit_batch("lambert+blinn", [s], precision="float32")
        assert r32.result[0] == 0
        np.testing.assert_allclose(r32.natural[0], r64.natural[0], rtol=2e-4)

    def test_batch_iterations_stay_low(self):
        """The rounding-tolerant trust region and ftol test: no long tail of iterations at the minimum."""
        rng = np.random.default_rng(8)
        batch = []
        for k in range(8):
            n = float(np.exp(rng.uniform(np.log(10), np.log(500))))
            truth = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(n)], np.stack([RHO, [0.1, 0.08, 0.06]]))
            batch.append(synth(rng, truth, width=0.15))
        r = fitkit.fit_batch("lambert+blinn", batch, chunk_size=8)
        assert np.all(r.result == 0)
        assert int(np.max(r.iterations)) <= 8
