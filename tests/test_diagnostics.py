"""The diagnostics' standard errors and condition number (fitkit/_fit/_diagnostics.py) against the textbook
computation: the full Jacobian of the residual and of the natural parameters by one jacfwd over the whole raw
vector, JᵀJ from it, NumPy's pseudo-inverse. The diagnostics take the scales' block of JᵀJ in closed form, which
holds only for residuals elementwise in the model values: every loss and robust weighting is checked here."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import data_synth as ds
import fitkit
# private on purpose: the diagnostics program and the pieces of the residual it differentiates
from fitkit._fit._core import fit_diagnostics_core
from fitkit._fit._data import prepare
from fitkit._fit._losses import get_robust
from fitkit._fit._options import FitOptions
from fitkit._fit._scan import loss_residual
from fitkit._model import Model
from fitkit._params import lobes_and_scales
from fitkit._spec import parse_spec

SPEC = "lambert+blinn:fresnel"  # two shape parameters (n, f0): the shapes' block, the scales' and the cross terms


def _reference(spec, opts, wi, wo, y, w, raw, loss, scale):
    data = prepare(wi, wo, y, w, jnp.float64)
    C = y.shape[-1]
    ratio = get_robust(opts.robust)

    def stacked(q):
        lobes, naturals, _, weights = lobes_and_scales(spec, q, C)
        r = loss_residual(opts, Model(lobes, weights)(data.wi, data.wo), data, ratio, scale).reshape(-1)
        return jnp.concatenate([r, *naturals, weights.reshape(-1)])

    J = np.asarray(jax.jacfwd(stacked)(jnp.asarray(raw)))
    M = y.size
    JtJ = J[:M].T @ J[:M]
    P = raw.shape[0]
    sigma2 = 2.0 * loss / max(int(np.sum(w > 0)) * C - P, 1)
    cov = sigma2 * np.linalg.pinv(JtJ, hermitian=True)
    G = J[M:]
    ev = np.linalg.eigvalsh(JtJ)
    return np.sqrt(np.maximum(np.diag(G @ cov @ G.T), 0.0)), np.max(np.abs(ev)) / np.min(np.abs(ev))


@pytest.mark.parametrize("loss, robust", [("l2", None), ("cosine", None), ("relative", None), ("cbrt", None),
                                          ("log", None), ("l2", "huber"), ("cosine", "cauchy")])
def test_standard_errors_match_the_full_jacobian(loss, robust):
    truth = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.BlinnPhong(60.0), 0.05)],
                         np.array([[0.5, 0.35, 0.2], [0.8, 0.8, 0.8]]), channels=("r", "g", "b"))
    s = ds.synthesize(truth, "cosine:n=256", noise="mult:0.02", seed=11)
    wi, wo, y, w = (np.asarray(a, np.float64) for a in (s.wi, s.wo, s.values, s.weights))
    spec = parse_spec(SPEC)
    # a point near the truth, not the optimum (the diagnostics are defined at any raw vector)
    fit = fitkit.fit(SPEC, s, loss="l2")
    raw = np.asarray(fit.params) + 0.01 * np.random.default_rng(3).standard_normal(fit.params.shape)
    opts = FitOptions(loss=loss, robust=robust)
    loss_value, scale = 1.234, 0.05
    out = jax.jit(lambda *a: fit_diagnostics_core(spec, opts, *a))(
        wi, wo, y, w, raw, loss_value, 0, 0, scale)
    stderr, cond = _reference(spec, opts, wi, wo, y, w, raw, loss_value, scale)
    assert 1.0 < cond < 1e9  # well conditioned: the comparison is not rounding amplified
    np.testing.assert_allclose(np.asarray(out["stderr"]), stderr, rtol=1e-7, atol=0.0)
    np.testing.assert_allclose(float(out["condition_number"]), cond, rtol=1e-6)
