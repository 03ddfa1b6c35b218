"""PolyLobe: a cut-off polynomial lobe of any degree."""

from ._abstract_polynomial import AbstractPolynomialLobe, check_coeffs
from ._base import as_float, check_scalar


class PolyLobe(AbstractPolynomialLobe):
    """f = Σₖ cₖ sᵏ with s = (u − u0)/(1 − u0) on u = N·H ≥ u0, zero below.

    The rescaled variable keeps low-degree polynomials accurate at high exponents:
    for large n, (N·H)ⁿ on u ≥ u0 = ε^{1/n} becomes exp(L(s − 1)), L = ln(1/ε),
    independent of n (docs/lobes.md). Normal albedo in closed form for any degree
    and cutoff (``fitkit._lobes._polynomial``). Non-negativity on the support is the
    caller's responsibility (``min_on_support``; the fitter parametrises in the
    Bernstein basis with non-negative coefficients, which guarantees it).

    Parameters
    ----------
    coeffs : sequence of float
        Ascending coefficients c₀ … c_K in s.
    cutoff : float in [0, 1)
        u0, the cosine of the largest half-angle the lobe reaches.
    """

    coeffs: object
    cutoff: object

    def __init__(self, coeffs, cutoff=0.0):
        check_coeffs("PolyLobe", "coeffs", coeffs)
        check_scalar("PolyLobe", "cutoff", cutoff, lower=0.0, upper=1.0, upper_open=True)
        self.coeffs = as_float(coeffs)
        self.cutoff = as_float(cutoff).astype(self.coeffs.dtype)

    @property
    def degree(self) -> int:
        return self.coeffs.shape[-1] - 1

    def power_coeffs(self):
        return self.coeffs

    def support_cutoff(self):
        return self.cutoff
