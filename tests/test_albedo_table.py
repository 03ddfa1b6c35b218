"""The tabulated energy bound of GGX with Schlick's Fresnel (``fitkit._fit._albedo_table``): the shipped table is
what ``fitkit.albedo`` computes, and its maximum follows the dense ``fitkit.max_albedo`` between the nodes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitkit
from fitkit._fit import _albedo_table as table
from fitkit._fit._energy import MARGIN, albedo_estimate_and_bound
from fitkit._lobes.ggx import GGX_MASKINGS


@pytest.mark.parametrize("masking", GGX_MASKINGS)
def test_shipped_table_is_the_quadrature(masking):
    """Three roughness rows (sharpest, middle, roughest) rebuilt now equal the file's (the file is current)."""
    rows = (0, table.N_ALPHA // 2, table.N_ALPHA - 1)
    fresh = table.build(masking, rows)
    shipped = table._tables()[masking][:, list(rows)]
    np.testing.assert_allclose(shipped, fresh, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("masking", GGX_MASKINGS)
def test_table_bound_follows_the_dense_max_albedo(masking):
    """At random (α, f0) between the nodes (α log-uniform over the fit's range, including the sharpest lobes,
    whose albedo peaks at 89.5°): the table's maximum within 0.2 % of ``fitkit.max_albedo`` and the bound
    (× MARGIN) above it — the energy constraint stays conservative."""
    rng = np.random.default_rng(7)
    alphas = np.exp(rng.uniform(np.log(1e-3), np.log(2.0), 12))
    alphas[:2] = (1.2e-3, 0.0045)
    for a, f0 in zip(alphas, rng.uniform(0.0, 1.0, 12)):
        lobe = fitkit.SchlickFresnel(fitkit.GGX(float(a), masking), float(f0))
        dense = float(fitkit.max_albedo(lobe).value)
        value = float(table.table_max_albedo(a, f0, masking, jnp.float64))
        assert abs(value / dense - 1) < 2e-3, (a, f0, value, dense)
        assert MARGIN * value >= dense


def test_the_fit_uses_the_table_and_differentiates_it():
    """``albedo_estimate_and_bound`` of a Fresnel GGX term is the table's, and its derivative in α and f0 is
    finite and matches central differences of the table itself."""
    spec = fitkit.parse_spec("lambert+ggx:fresnel")
    term = spec.terms[1]

    def bound(p):
        lobe = fitkit.SchlickFresnel(fitkit.GGX(p[0]), p[1])
        return albedo_estimate_and_bound(term, lobe, jnp.float64)[0]

    p = jnp.array([0.13, 0.3])
    assert float(bound(p)) == pytest.approx(float(table.table_max_albedo(0.13, 0.3, "correlated", jnp.float64)))
    g = np.asarray(jax.grad(bound)(p))
    h = 1e-6
    fd = [(float(bound(p + h * e)) - float(bound(p - h * e))) / (2 * h) for e in np.eye(2)]
    assert np.all(np.isfinite(g)) and np.allclose(g, fd, rtol=1e-4, atol=1e-8)


@pytest.mark.parametrize("masking", GGX_MASKINGS)
def test_compiled_derivatives_of_the_table_are_its_differences(masking):
    """Under ``jit``, as the fit's programs take them, forward (the Levenberg–Marquardt Jacobian) and reverse
    derivatives of the table's maximum in α and f0 match central differences at random (α, f0). A max reduction
    differentiated by JAX's rule gave a forward derivative of 0 at most points under ``jit`` (fitkit/_fit/
    _albedo_table.py) while the same derivative outside ``jit`` was right."""
    def value(p):
        return table.table_max_albedo(p[0], p[1], masking, jnp.float64)

    forward = jax.jit(jax.jacfwd(value))
    reverse = jax.jit(jax.grad(value))
    compiled = jax.jit(value)
    rng = np.random.default_rng(7)
    h = 1e-7
    for _ in range(40):
        p = jnp.array([np.exp(rng.uniform(np.log(2e-3), np.log(1.5))), rng.uniform(0.01, 0.95)])
        fd = np.array([(float(compiled(p + h * e)) - float(compiled(p - h * e))) / (2 * h) for e in np.eye(2)])
        for got in (np.asarray(forward(p)), np.asarray(reverse(p))):
            # a node of the α grid (piecewise linear in ln α) can fall between p ± h: loose in α there
            assert abs(got[1] - fd[1]) <= 1e-6 + 1e-5 * abs(fd[1]), (p, got, fd)
            assert abs(got[0] - fd[0]) <= 1e-3 + 1e-2 * abs(fd[0]), (p, got, fd)
