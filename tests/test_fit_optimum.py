"""Fits at their optimum under the energy constraint (issue 14): no degenerate basins.

The long versions (every default-ladder spec, more truths, the Cornell files) are in
benchmarks/fit_optimum.py; these are the short ones.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import data_synth as ds
import fitkit
from fitkit._fit._core import _projected_data, projected_parts
from fitkit._fit._data import prepare
from fitkit._fit._options import fit_options

from .helpers import gonio_directions


def glossy_truth(rng, diffuse=True):
    """Lambert + GGX(α)·Schlick(F0) with α log-uniform in [0.01, 0.5], F0 uniform in [0.02, 0.9]."""
    alpha = float(np.exp(rng.uniform(np.log(0.01), np.log(0.5))))
    f0 = float(rng.uniform(0.02, 0.9))
    kd = rng.uniform(0.0, 0.5, 3) if diffuse else np.zeros(3)
    ks = rng.uniform(0.3, 1.0) * np.ones(3)
    lobe = fitkit.SchlickFresnel(fitkit.GGX(alpha), f0)
    return fitkit.Model([fitkit.Lambert(), lobe], np.stack([kd, ks])), alpha


def campaign(rng, model, width, n=900, noise=0.02):
    wi, wo = gonio_directions(rng, n, width=width)
    v = np.asarray(model(jnp.asarray(wi), jnp.asarray(wo)))
    v = v * (1 + noise * rng.standard_normal(v.shape))
    return fitkit.Samples(wi, wo, v, channels=("r", "g", "b"), negative="keep")


def held_out_error(model, truth, rng, width, n=900):
    wi, wo = gonio_directions(rng, n, width=width)
    f = np.asarray(model(jnp.asarray(wi), jnp.asarray(wo)))
    y = np.asarray(truth(jnp.asarray(wi), jnp.asarray(wo)))
    c2 = wi[:, 2:3] ** 2
    return float(np.sqrt(np.sum(c2 * (f - y) ** 2) / np.sum(c2 * y**2)))


@pytest.mark.parametrize("spec", ["lambert+ggx:fresnel", "lambert+poly4", "lambert+poly4:fresnel"])
def test_strict_is_the_free_optimum_wherever_that_is_feasible(spec):
    """Random glossy truths, with and without diffuse: where the unconstrained fit conserves energy the
    strict fit reaches its loss (1e-6 relative); elsewhere it sits on the bound, below the free loss
    of any feasible point we can name (the free optimum scaled into the budget)."""
    rng = np.random.default_rng(sum(map(ord, spec)))
    feasible = 0
    for k in range(3):
        truth, alpha = glossy_truth(rng, diffuse=k != 1)
        s = campaign(rng, truth, width=max(alpha, 0.02))
        free = fitkit.fit(spec, s, loss="cosine", energy="none", throw=False)
        strict = fitkit.fit(spec, s, loss="cosine", throw=False)
        free_max = np.asarray(fitkit.max_albedo(free.model).value)
        assert np.all(np.asarray(fitkit.max_albedo(strict.model).value) <= 1 + 1e-6)
        if np.all(free_max <= 1.0):
            feasible += 1
            assert not strict.constraint_active
            assert strict.loss == pytest.approx(free.loss, rel=1e-6), (k, strict.loss, free.loss)
        else:
            assert strict.constraint_active
            assert strict.loss >= free.loss * (1 - 1e-9)
    assert feasible >= 1


def test_glossy_black_plastic_is_not_explained_by_lambert():
    """The reported failure: a black glossy dielectric (no diffuse to speak of) under the strict fit
    returned `successful` with Lambert holding the whole budget and rel-RMSE ≈ 1."""
    rng = np.random.default_rng(11)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.05), 0.04)],
                         np.array([[0.01, 0.01, 0.01], [1.0, 1.0, 1.0]]))
    s = campaign(rng, truth, width=0.05)
    r = fitkit.fit("lambert+ggx:fresnel", s, loss="cosine")
    assert r.converged and not r.constraint_active
    assert r.rel_rmse < 0.03, r
    assert float(r.model.lobes[1].lobe.alpha) == pytest.approx(0.05, rel=0.05)
    assert held_out_error(r.model, truth, rng, 0.05) < 0.02


def test_constrained_optimum_matches_an_independent_solver():
    """Data whose albedo is 1.3 (unphysical): the strict lambert+blinn fit is the constrained least-squares
    optimum, checked against scipy's SLSQP on the closed-form constraint kd + ks·A(n) ≤ 1 per channel."""
    rng = np.random.default_rng(3)
    lobe = fitkit.BlinnPhong(50.0)
    truth = fitkit.Model([fitkit.Lambert(), lobe],
                         np.stack([[1.0, 0.8, 0.6], np.full(3, 0.3 / float(lobe.normal_albedo()))]))
    s = campaign(rng, truth, width=0.15, noise=0.01)
    r = fitkit.fit("lambert+blinn", s, loss="cosine")
    assert r.converged and r.constraint_active
    wi, wo, y = np.asarray(s.wi), np.asarray(s.wo), np.asarray(s.values)
    h = wi + wo
    u = h[:, 2] / np.linalg.norm(h, axis=1)
    ci = wi[:, 2:3]

    def unpack(p):
        n = math.exp(p[0])
        A = 8 * math.pi * (n + 2 ** (-n / 2)) / ((n + 2) * (n + 4))
        return n, A, p[1:4], p[4:7]

    def loss(p):
        n, _, kd, ks = unpack(p)
        f = kd[None] / math.pi + ks[None] * (u**n)[:, None]
        return 0.5 * np.sum(((f - y) * ci) ** 2)

    def energy(p):
        n, A, kd, ks = unpack(p)
        return 1.0 - (kd + ks * A)

    best = None
    for n0 in (20.0, 50.0, 120.0):
        A0 = 8 * math.pi * (n0 + 2 ** (-n0 / 2)) / ((n0 + 2) * (n0 + 4))
        p0 = np.r_[math.log(n0), 0.5, 0.4, 0.3, [0.1 / A0] * 3]
        res = scipy.optimize.minimize(loss, p0, method="SLSQP", constraints=[{"type": "ineq", "fun": energy}],
                                      bounds=[(0, 12)] + [(0, None)] * 6, options=dict(ftol=1e-15, maxiter=2000))
        if best is None or res.fun < best.fun:
            best = res
    assert np.all(energy(best.x) >= -1e-9)
    assert r.loss <= best.fun * (1 + 1e-6), (r.loss, best.fun)
    assert np.all(np.asarray(r.max_albedo) <= 1 + 1e-9)
    assert np.max(np.asarray(r.max_albedo)) > 1 - 1e-6  # on the bound


def test_metal_beyond_the_budget_is_fitted_on_the_bound():
    """A metal with a bright Fresnel lobe (albedo > 1 at grazing): the strict fit keeps the highlight
    (the specular lobe holds the budget), it does not fall back to a diffuse model."""
    rng = np.random.default_rng(5)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.15), 0.9)],
                         np.array([[0.0, 0.0, 0.0], [1.6, 1.4, 1.2]]))
    s = campaign(rng, truth, width=0.15)
    r = fitkit.fit("lambert+ggx:fresnel", s, loss="cosine", throw=False)
    assert r.constraint_active and r.result_name == "successful", r
    assert np.all(np.asarray(fitkit.max_albedo(r.model).value) <= 1 + 1e-6)
    w = np.asarray(r.model.weights)
    share_spec = w[1] * float(fitkit.max_albedo(r.model.lobes[1]).value)
    assert np.all(share_spec > 2 * w[0] * math.pi)  # the specular lobe holds most of the energy
    assert float(r.model.lobes[1].lobe.alpha) == pytest.approx(0.15, rel=0.25)  # the bound moves it: 0.127
    assert r.rel_rmse < 0.3


@pytest.mark.parametrize("alpha, f0, ks, seed", [(0.2, 0.04, 3.0, 1), (0.05, 0.9, 1.3, 4), (0.25, 0.02, 5.0, 5)])
def test_strict_fresnel_ggx_ends_at_a_stationary_point_of_its_objective(alpha, f0, ks, seed):
    """Truths beyond the budget (max albedo 1.1–1.7): the strict ``lambert+ggx:fresnel`` fit ends where the strict
    objective (scales projected under the budget, each lobe over its albedo bound) is stationary, and no point
    of a random search around it is lower. Its Levenberg–Marquardt Jacobian runs through the albedo table's
    maximum; with that maximum's forward derivative 0 under ``jit`` (fitkit/_fit/_albedo_table.py) the last truth
    ended "successful" at loss 3.42, the gradient (−3.7, −0.97), against 2.65 here."""
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(alpha), f0)],
                         np.array([[0.5, 0.4, 0.3], [ks, ks, ks]]), channels=("r", "g", "b"))
    s = ds.synthesize(truth, "cosine:n=600", noise="mult:0.01", seed=seed)
    r = fitkit.fit("lambert+ggx:fresnel", s, loss="cosine", throw=False)
    assert r.constraint_active and r.result_name == "successful", r
    spec = fitkit.parse_spec("lambert+ggx:fresnel")
    opts = fit_options("test", None, {"loss": "cosine"})
    pdata = _projected_data(spec, opts, prepare(s.wi, s.wo, s.values, s.weights, jnp.float64))

    def objective(theta):
        return 0.5 * jnp.sum(projected_parts(spec, opts, theta, pdata, strict=True)[1] ** 2)

    theta = jnp.asarray(r.params[:2])
    assert float(objective(theta)) == pytest.approx(r.loss, rel=1e-9)
    grad = np.asarray(jax.jit(jax.grad(objective))(theta))
    assert np.max(np.abs(grad)) <= 1e-3 * max(r.loss, 1.0), (r.loss, grad)
    around = np.asarray(theta) + np.random.default_rng(0).normal(size=(200, 2)) * 0.02
    lowest = float(np.min(np.asarray(jax.jit(jax.vmap(objective))(jnp.asarray(around)))))
    assert r.loss <= lowest * (1 + 1e-6), (r.loss, lowest)


def test_blinn_truth_by_a_polynomial_lobe():
    """Blinn–Phong truths (n = 140, 850): lambert+poly4 within 2 % on held-out directions."""
    for n in (140.0, 850.0):
        rng = np.random.default_rng(int(n))
        lobe = fitkit.BlinnPhong(n)
        truth = fitkit.Model([fitkit.Lambert(), lobe],
                             np.stack([[0.3, 0.2, 0.1], np.full(3, 0.05 / float(lobe.normal_albedo()))]))
        width = 1 / math.sqrt(n)
        r = fitkit.fit("lambert+poly4", campaign(rng, truth, width=width), loss="cosine")
        assert r.converged
        assert held_out_error(r.model, truth, rng, width) <= 0.02, n
        b = np.asarray(r.natural[:5])
        assert b[0] == 0 and np.all(np.diff(b) >= -1e-12) and b[-1] == pytest.approx(1.0)


def test_polynomial_ndf_on_a_ggx_truth():
    """GGX truth (α = 0.3, F0 = 0.05, height-correlated Smith): the polynomial NDF with the same masking."""
    rng = np.random.default_rng(7)
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.3), 0.05)],
                         np.array([[0.2, 0.3, 0.4], [1.0, 1.0, 1.0]]))
    r = fitkit.fit("lambert+ndfpoly4:fresnel", campaign(rng, truth, width=0.3), loss="cosine")
    assert r.converged
    assert held_out_error(r.model, truth, rng, 0.3) <= 0.15
    assert np.all(np.asarray(fitkit.max_albedo(r.model).value) <= 1 + 1e-6)


@pytest.mark.parametrize("with_peak", [True, False])
def test_vanished_lobe_is_reported(with_peak):
    """A specular lobe at zero weight is `lobe_vanished` when the residual has a peak a lobe could explain
    (a highlight the model misses), and not flagged on purely diffuse data (zero is then right)."""
    from fitkit._fit._diagnostics import diagnostics
    from fitkit._fit._data import prepare

    rng = np.random.default_rng(9)
    lobe = fitkit.BlinnPhong(300.0)
    ks = 0.3 / float(lobe.normal_albedo()) if with_peak else 0.0
    truth = fitkit.Model([fitkit.Lambert(), lobe], np.stack([[0.4, 0.4, 0.4], np.full(3, ks)]))
    s = campaign(rng, truth, width=0.06)
    spec = fitkit.parse_spec("lambert+ggx:fresnel")
    data = prepare(s.wi, s.wo, s.values, s.weights, jnp.float64)
    theta = jnp.concatenate([t.init_raw(300.0, jnp.float64) for t in spec.terms])
    # Lambert at the data's mean level, the GGX lobe at weight exp(−300): "carries no energy"
    raw = jnp.concatenate([theta, jnp.log(jnp.asarray([[0.4] * 3, [1e-130] * 3])).reshape(-1)])
    opts = fitkit.FitOptions(loss="cosine")
    out = diagnostics(spec, opts, data, raw, jnp.asarray(1.0), jnp.asarray(0), jnp.asarray(3), jnp.asarray(1.0))
    expected = fitkit.RESULTS.lobe_vanished._value if with_peak else fitkit.RESULTS.successful._value
    assert int(out["result"]) == int(expected)


def test_vanished_check_of_a_batch_is_the_check_of_each_element():
    """The vanished-lobe probe runs for a vmapped batch only when one of its elements has a dead lobe
    (``_diagnostics._where_dead``): every element's code is the one its own diagnostics give, in batches with
    a vanished lobe, with a dead lobe that is right (diffuse data), and with no dead lobe at all."""
    import jax

    from fitkit._fit._data import prepare
    from fitkit._fit._diagnostics import diagnostics

    rng = np.random.default_rng(9)
    spec = fitkit.parse_spec("lambert+ggx:fresnel")
    opts = fitkit.FitOptions(loss="cosine")
    theta = jnp.concatenate([t.init_raw(300.0, jnp.float64) for t in spec.terms])
    lobe = fitkit.BlinnPhong(300.0)
    datas, raws = [], []
    for with_peak, alive in ((True, False), (False, False), (True, True), (False, True)):
        ks = 0.3 / float(lobe.normal_albedo()) if with_peak else 0.0
        truth = fitkit.Model([fitkit.Lambert(), lobe], np.stack([[0.4, 0.4, 0.4], np.full(3, ks)]))
        s = campaign(rng, truth, width=0.06)
        datas.append(prepare(s.wi, s.wo, s.values, s.weights, jnp.float64))
        raws.append(jnp.concatenate([theta, jnp.log(jnp.asarray([[0.4] * 3, [0.3 if alive else 1e-130] * 3]))
                                     .reshape(-1)]))

    def codes(data, raw):
        return diagnostics(spec, opts, data, raw, jnp.asarray(1.0), jnp.asarray(0), jnp.asarray(3),
                           jnp.asarray(1.0))["result"]

    one = [int(codes(d, r)) for d, r in zip(datas, raws)]
    assert one[:2] == [int(fitkit.RESULTS.lobe_vanished._value), int(fitkit.RESULTS.successful._value)]
    batched = jax.jit(jax.vmap(codes))
    for members in ((0, 1, 2, 3), (1, 3), (2, 3), (0, 2)):
        stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[datas[k] for k in members])
        got = batched(stacked, jnp.stack([raws[k] for k in members]))
        assert [int(c) for c in got] == [one[k] for k in members], members


def test_probe_of_a_batch_is_one_cond_on_any_dead_element():
    """``_where_dead`` under ``vmap`` is one cond on "any element dead" around the vmapped probe (a plain cond on
    a batched predicate becomes a select that runs the probe for every element), with the values of
    ``dead & probe`` per element, batched or not."""
    import jax

    from fitkit._fit._diagnostics import _where_dead

    f = _where_dead(lambda x: jnp.sum(x) > 0)
    dead = jnp.asarray([True, False, True])
    x = jnp.asarray([[1.0, 2.0], [3.0, 4.0], [-5.0, 1.0]])
    jaxpr = jax.make_jaxpr(jax.vmap(f))(dead, x)
    conds = [e for e in jaxpr.eqns if e.primitive.name == "cond"]
    assert len(conds) == 1 and not any(e.primitive.name == "select_n" for e in jaxpr.eqns), jaxpr
    assert [bool(v) for v in jax.vmap(f)(dead, x)] == [True, False, False]
    assert not any(bool(v) for v in jax.vmap(f)(jnp.zeros(3, bool), x))
    assert [bool(f(d, v)) for d, v in zip(dead, x)] == [True, False, False]
    assert [bool(v) for v in jax.vmap(f, in_axes=(None, 0))(jnp.asarray(True), x)] == [True, True, False]


def test_glossy_fits_never_end_successful_with_a_dead_lobe():
    """Over glossy truths and the mismatched families that struggle most with them: a specular lobe at
    (near) zero energy is never reported `successful`."""
    rng = np.random.default_rng(21)
    for k in range(3):
        truth, alpha = glossy_truth(rng, diffuse=k != 0)
        s = campaign(rng, truth, width=max(alpha, 0.02))
        for spec in ("lambert+ggx:fresnel", "lambert+cosquad"):
            r = fitkit.fit(spec, s, loss="cosine", throw=False)
            share = np.asarray(r.model.weights)[1] * float(fitkit.max_albedo(r.model.lobes[1]).value)
            if np.max(share) < 1e-4:
                assert r.result_name != "successful", (spec, k, r)
