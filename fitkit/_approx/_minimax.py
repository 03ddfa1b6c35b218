"""Energy-exact minimax polynomial approximations of cosⁿ-type lobes (issue 4).

Problem. Given a target profile g(u), u = N·H (``fitkit._approx._targets``), find a
cut-off polynomial lobe p(s) = Σₖ cₖ sᵏ, s = (u − u0)/(1 − u0) on u ≥ u0 and 0 below
(:class:`fitkit.PolyLobe`), minimising the maximum error relative to the peak over
the whole domain (below the cutoff too, where the error is g itself), subject to

- p(s) ≥ 0 on s ∈ [0, 1]           (a BRDF is non-negative),
- p(0) = 0, and p'(0) = 0 with ``c1=True``  (continuity at the cutoff),
- A(p) = A(g)                      (normal-incidence albedo, the seed paper's energy
                                    condition, Lyashenko et al. 2010 eq. 5–6).

For a fixed u0 every condition is linear in c and the albedo is a linear form
A(p) = Σₖ cₖ aₖ(u0) (the closed form of ``fitkit._lobes._polynomial``), so the problem
is the linear program (discretised on a dense grid of s, Chebyshev-clustered)

    minimise t  subject to  |V c − g| ≤ t,  V c ≥ 0,  a·c = A,  t ≥ max_{u<u0} g,

solved with HiGHS (``scipy.optimize.linprog``). The cutoff is then optimised by a
1-D search in log(1 − u0): a scan over the range where g falls from 0.8 to 10⁻¹⁴ of
its peak (plus u0 = 0), then bounded Brent refinement in the best bracket. The final
coefficients are solved on a finer grid and rescaled by A(g)/A(p) so the albedo
equality holds to rounding (≈1e-15), not to the LP's feasibility tolerance.

For large n, uⁿ on u ≥ u0 = ε^{1/n} tends to exp(L(s − 1)), L = ln(1/ε) (docs/lobes.md),
so the optimal L and the coefficients in s converge and a table over n is smooth.

The seed paper's full-hemisphere forms (``form="cosquad"``/``"coscubic"``: u0 = 0, no
continuity condition) are fitted by the same LP or, with ``method="lstsq"``, by
least squares with the albedo equality (KKT system; non-negativity is then only
reported, as in the paper).

scipy is needed here (table generation, not the JAX fitting path).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._albedo import normal_albedo
from .._lobes import CosCubic, CosQuadratic, PolyLobe, Scaled
from .._validate import validate_method
from ._metrics import Metrics, profile_metrics
from ._targets import INV_SQRT2, Target, as_target

FORMS = {"poly": None, "cosquad": 2, "coscubic": 3}
METHODS = ("minimax", "lstsq")
_SCAN = 28
_COARSE = 240
_FINE = 1600
# Tight feasibility so that non-negativity and the albedo row hold to ~1e-12, not 1e-7.
_HIGHS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def _linprog():
    try:
        from scipy.optimize import linprog
    except ImportError as exc:  # pragma: no cover - scipy is installed with the test extra
        raise ImportError("fitkit.approximate needs scipy (scipy.optimize.linprog with HiGHS); "
                          "install it with `pip install scipy`") from exc
    return linprog


def monomial_albedos(degree: int, u0: float) -> np.ndarray:
    """aₖ = normal albedo of sᵏ on the support u ≥ u0, k = 0…degree (NumPy float64).

    The closed form of ``fitkit._lobes._polynomial.poly_normal_albedo`` with one
    coefficient set to 1.
    """
    d = 1.0 - u0
    w = np.array([2 * u0**3 - u0, (6 * u0**2 - 1) * d, 6 * u0 * d**2, 2 * d**3])
    s_lo = max(0.0, (INV_SQRT2 - u0) / d)
    m = np.arange(degree + 4, dtype=float)
    mom = (1.0 - s_lo ** (m + 1)) / (m + 1)
    return np.array([8.0 * math.pi * d * np.dot(w, mom[k:k + 4]) for k in range(degree + 1)])


def _s_grid(count: int) -> np.ndarray:
    x = np.linspace(0.0, 1.0, count)
    return np.unique(np.concatenate([x, 0.5 - 0.5 * np.cos(math.pi * x)]))


def _tail_bound(target: Target, u0: float) -> float:
    """max g over [u_lo, u0): the error below the cutoff, fixed by u0 alone."""
    if u0 <= target.lo:
        return 0.0
    u = np.linspace(target.lo, u0, 257)
    return float(target.profile(u).max()) / target.peak


def _solve(target: Target, degree: int, u0: float, count: int, *, continuity: int, match_energy: bool,
           extra_s=()):
    """LP at fixed u0 → (t, coeffs scaled to the target's peak) or (inf, None).

    ``extra_s``: additional points in s for the non-negativity rows (cutting planes).
    """
    linprog = _linprog()
    s = np.unique(np.concatenate([_s_grid(count), np.asarray(extra_s, float)]))
    u = u0 + (1.0 - u0) * s
    g = target.profile(u) / target.peak
    k = degree + 1
    V = s[:, None] ** np.arange(k)
    e = (u >= target.lo)
    Ve, ge = V[e], g[e]
    one = np.ones((Ve.shape[0], 1))
    A_ub = np.vstack([np.hstack([Ve, -one]), np.hstack([-Ve, -one]), np.hstack([-V, np.zeros((V.shape[0], 1))])])
    b_ub = np.concatenate([ge, -ge, np.zeros(V.shape[0])])
    bounds = [(None, None)] * k + [(_tail_bound(target, u0), None)]
    if continuity >= 1:
        bounds[0] = (0.0, 0.0)
        bounds[1] = (0.0, 0.0) if continuity >= 2 else (0.0, None)
    if continuity >= 2 and k > 2:
        bounds[2] = (0.0, None)
    a = monomial_albedos(degree, u0)
    goal = target.albedo / target.peak
    kw = {}
    if match_energy:
        kw = dict(A_eq=np.append(a / goal, 0.0)[None, :], b_eq=np.array([1.0]))
    c = np.zeros(k + 1)
    c[-1] = 1.0
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs", options=_HIGHS, **kw)
    if res.status != 0:
        return math.inf, None
    return float(res.x[-1]), res.x[:k] * target.peak


def _poly_min(coeffs):
    """(min of p on s ∈ [0, 1], the s where it is reached): endpoints and critical points."""
    c = np.asarray(coeffs, float)
    cand = [0.0, 1.0]
    if c.size > 2:
        r = np.polynomial.polynomial.polyroots(np.polynomial.polynomial.polyder(c))
        r = r[np.abs(r.imag) < 1e-9].real
        cand += [x for x in r if 0.0 <= x <= 1.0]
    cand = np.array(cand)
    v = np.polynomial.polynomial.polyval(cand, c)
    i = int(np.argmin(v))
    return float(v[i]), float(cand[i])


def _lstsq(target: Target, degree: int, lo: float, match_energy: bool):
    """Least squares in u over [lo, 1] (uniform weight) with the albedo equality (KKT)."""
    u = np.linspace(lo, 1.0, 4001)
    V = u[:, None] ** np.arange(degree + 1)
    g = target.profile(u)
    H = V.T @ V
    r = V.T @ g
    if not match_energy:
        return np.linalg.solve(H, r)
    a = monomial_albedos(degree, 0.0)
    kkt = np.block([[H, a[:, None]], [a[None, :], np.zeros((1, 1))]])
    return np.linalg.solve(kkt, np.append(r, target.albedo))[:-1]


def _search_range(target: Target):
    """log(1 − u0) bracket: from where g = 0.8 peak down to where g = 1e-14 peak."""
    u = 1.0 - np.geomspace(1e-12, 1.0 - target.lo, 4000)[::-1]
    g = target.profile(u) / target.peak
    hi_u = u[g <= 0.8].max() if np.any(g <= 0.8) else target.lo
    lo_u = u[g >= 1e-14].min() if np.any(g >= 1e-14) else target.lo
    x_lo = math.log(max(1.0 - hi_u, 1e-12))
    x_hi = math.log(max(1.0 - lo_u, 1e-12))
    if x_hi - x_lo < 1e-3:
        x_lo -= 1.0
    return x_lo, min(x_hi, -1e-12)


def best_cutoff(target: Target, degree: int, *, continuity: int = 1, match_energy: bool = True,
                samples: int = _COARSE) -> float:
    """The cutoff u0 minimising the LP optimum (scan + bounded Brent in log(1 − u0))."""
    from scipy.optimize import minimize_scalar

    def value(x):
        return _solve(target, degree, 1.0 - math.exp(x), samples, continuity=continuity,
                      match_energy=match_energy)[0]

    x_lo, x_hi = _search_range(target)
    xs = np.linspace(x_lo, x_hi, _SCAN)
    vals = np.array([value(x) for x in xs])
    zero = _solve(target, degree, 0.0, samples, continuity=continuity, match_energy=match_energy)[0]
    i = int(np.argmin(vals))
    if zero <= vals[i]:
        return 0.0
    a, b = xs[max(i - 1, 0)], xs[min(i + 1, len(xs) - 1)]
    res = minimize_scalar(value, bounds=(a, b), method="bounded", options={"xatol": 1e-5})
    x = float(res.x) if res.fun <= vals[i] else float(xs[i])
    return 1.0 - math.exp(x)


def _solve_nonnegative(target, degree, u0, samples, continuity, match_energy, rounds: int = 6):
    """The LP with cutting planes: add the polynomial's minima to the grid until p ≥ 0 on [0, 1].

    The grid constraint V c ≥ 0 holds at grid points only; where the optimum touches
    zero between them (a double root) it can dip by ~1e-7 of the peak.
    """
    extra = []
    coeffs = None
    for _ in range(rounds):
        _, coeffs = _solve(target, degree, u0, samples, continuity=continuity, match_energy=match_energy,
                           extra_s=extra)
        if coeffs is None:
            return None
        low, where = _poly_min(coeffs)
        if low >= -1e-14 * target.peak:
            break
        extra += [where, max(where - 1e-4, 0.0), min(where + 1e-4, 1.0)]
    return coeffs


@dataclasses.dataclass(frozen=True)
class Approximation:
    """A fitted approximation of a target lobe.

    Attributes
    ----------
    target : Target
        The target (kind, parameter, profile, exact albedo).
    form : str
        ``"poly"`` (:class:`fitkit.PolyLobe`), ``"cosquad"`` or ``"coscubic"`` (seed forms).
    degree : int
    lobe : fitkit lobe
        The approximation at the target's scale: ``normal_albedo(lobe)`` equals the
        target's normal albedo (to ~1e-15 relative).
    cutoff : float
        u0 (0 for the seed's full-hemisphere forms).
    coeffs : ndarray
        Ascending coefficients in s = (u − u0)/(1 − u0), at the target's scale.
    normalization : float
        1 / normal_albedo(lobe): ``normalization * lobe`` has unit normal albedo and
        approximates ``fitkit.normalized(target lobe)``.
    metrics : Metrics
        ``fitkit._approx._metrics``.
    method : str
        ``"minimax"`` or ``"lstsq"``.
    """

    target: Target
    form: str
    degree: int
    lobe: object
    cutoff: float
    coeffs: np.ndarray
    normalization: float
    metrics: Metrics
    method: str = "minimax"
    c1: bool = False

    def profile(self, u):
        """The approximation as a function of u (NumPy)."""
        u = np.asarray(u, float)
        s = (u - self.cutoff) / (1.0 - self.cutoff)
        return np.where(u >= self.cutoff, np.polynomial.polynomial.polyval(s, self.coeffs), 0.0)

    def normalized(self):
        """``Scaled(lobe, normalization)``: unit normal albedo."""
        return Scaled(self.lobe, self.normalization)


def _make_lobe(form: str, coeffs, cutoff):
    if form == "poly":
        return PolyLobe(np.asarray(coeffs), cutoff)
    if form == "cosquad":
        return CosQuadratic(coeffs[2], coeffs[1], coeffs[0])
    return CosCubic(coeffs[3], coeffs[2], coeffs[1], coeffs[0])


def approximate(target, degree: int | None = None, *, form: str = "poly", c1: bool = False,
                method: str = "minimax", domain: str = "hemisphere", match_energy: bool = True,
                samples: int = _FINE, cutoff: float | None = None, max_albedo: bool = False) -> Approximation:
    """Fit an energy-exact minimax polynomial lobe to a target lobe (module docstring).

    Parameters
    ----------
    target : (str, float) or fitkit lobe
        ``("blinn", n)``, ``("phong", n)``, ``("ggx", alpha)`` (also ``"schlick"``,
        ``"lyon"``), or a BlinnPhong/Phong/GGX/Schlick/Lyon lobe.
    degree : int
        Polynomial degree (1…12) for ``form="poly"``; implied (2, 3) for the seed forms.
    form : {"poly", "cosquad", "coscubic"}
        PolyLobe with an optimised cutoff, or the seed paper's full-hemisphere
        cosine-quadratic / cosine-cubic (Lyashenko et al. 2010, eqs. 3–4).
    c1 : bool
        Also impose p'(0) = 0 (C¹ at the cutoff); ``form="poly"`` only.
    method : {"minimax", "lstsq"}
        ``"lstsq"`` is for the seed forms only (their published fitting method).
    domain : {"hemisphere", "normal"}
        Seed forms: fit over u ∈ [0, 1] or over u ∈ [1/√2, 1], the range seen at
        normal incidence. The error is always measured over the target's whole domain.
    match_energy : bool
        Impose the albedo equality (default). ``False`` gives the unconstrained
        minimax, for comparison only.
    samples : int
        Grid points in s for the final LP.
    cutoff : float, optional
        Fix u0 instead of optimising it.
    max_albedo : bool
        Also measure the maximum albedo over incidence (``fitkit.max_albedo``, ~1 s).

    Returns
    -------
    Approximation

    Examples
    --------
    >>> a = approximate(("blinn", 100.0), 3)                      # doctest: +SKIP
    >>> a.metrics.max_error < 0.02                                 # doctest: +SKIP
    True
    """
    validate_method(form, FORMS, "approximate", "form")
    validate_method(method, METHODS, "approximate", "method")
    validate_method(domain, ("hemisphere", "normal"), "approximate", "domain")
    tgt = as_target(target)
    implied = FORMS[form]
    if implied is not None:
        if degree not in (None, implied):
            raise ValueError(f"approximate(form={form!r}) has degree {implied}, got degree={degree!r}")
        degree = implied
        if c1:
            raise ValueError(f"approximate(c1=True) needs form='poly' (the {form} form has no cutoff)")
    elif not isinstance(degree, int) or not 1 <= degree <= 12 or (c1 and degree < 2):
        raise ValueError(f"approximate(degree={degree!r}) must be an integer in [1, 12] ([2, 12] with c1=True)")
    if method == "lstsq" and form == "poly":
        raise ValueError("approximate(method='lstsq') is for the seed forms; form='poly' is minimax")

    if form == "poly":
        continuity = 2 if c1 else 1
        if cutoff is None:
            u0 = best_cutoff(tgt, degree, continuity=continuity, match_energy=match_energy)
        else:
            u0 = float(cutoff)
            if not 0.0 <= u0 < 1.0:
                raise ValueError(f"approximate(cutoff={cutoff!r}) must lie in [0, 1)")
        coeffs = _solve_nonnegative(tgt, degree, u0, samples, continuity, match_energy)
        if coeffs is None:
            raise RuntimeError(f"approximate: the linear program is infeasible for {tgt.label}, "
                               f"degree {degree}, cutoff {u0!r}")
    else:
        u0 = 0.0
        lo = max(tgt.lo, INV_SQRT2 if domain == "normal" else 0.0)
        if method == "lstsq":
            coeffs = _lstsq(tgt, degree, lo, match_energy)
        else:
            fit_t = dataclasses.replace(tgt, lo=lo)
            coeffs = _solve_nonnegative(fit_t, degree, 0.0, samples, 0, match_energy)
            if coeffs is None:
                raise RuntimeError(f"approximate: the linear program is infeasible for {tgt.label}, form {form}")

    coeffs = np.asarray(coeffs, float)
    if match_energy:
        # Exact energy: one rescale by the closed-form albedo ratio (LP tolerance → rounding).
        for _ in range(2):
            a = float(normal_albedo(_make_lobe(form, coeffs, u0)))
            coeffs = coeffs * (tgt.albedo / a)
    lobe = _make_lobe(form, coeffs, u0)
    a_lobe = float(normal_albedo(lobe))
    approx = Approximation(tgt, form, degree, lobe, u0, coeffs, 1.0 / a_lobe,
                           Metrics(0, 0, 0, 0, 0, 0), method, c1)
    metrics = profile_metrics(tgt, approx.profile, a_lobe, cutoff=u0 if form == "poly" else None,
                              lobe=lobe, max_albedo=max_albedo)
    return dataclasses.replace(approx, metrics=metrics)
