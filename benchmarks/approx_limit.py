"""Independent check of the minimax limit of fitkit.approximate (issue 4, docs/approximation.md).

    python benchmarks/approx_limit.py --degrees 2                                       # ~12 min
    python benchmarks/approx_limit.py --degrees 3,4,5 --exponents 1,100,1000 --quick   # ~8 min

(times on the shared 2-core machine, both running at once; all degrees and n: ~30 min)

Problem (the issue's): p(s) = Σₖ cₖ sᵏ, s = (u − u0)/(1 − u0) on u ≥ u0, 0 below, minimising
the max error relative to the peak over u ∈ [0, 1] (below u0 the error is the target itself),
subject to p ≥ 0 on [0, 1], p(0) = 0 (optionally p'(0) = 0, C¹) and the normal albedo
A(p) = A(g) exactly. Nothing of fitkit's search is used here; only its final results are
compared (``fitkit.approximate``).

Normal albedo (the core's closed form, fitkit/_lobes/_polynomial.py, docs/lobes/poly_lobe.md):

    A(p) = 8π ∫_{max(u0, 1/√2)}^{1} p(s(u)) (2u³ − u) du,

here computed by Gauss–Legendre quadrature (exact for these polynomial integrands), and for
g = uⁿ in closed form, A(g) = 8π [2(1 − a^{n+4})/(n + 4) − (1 − a^{n+2})/(n + 2)], a = 1/√2.

Large-n limit: with u0 = 1 − L/n, uⁿ → exp(−L(1 − s)) on the support, the tail below u0 is
at most u0ⁿ → e^{−L}, the weight 8π δ (2u³ − u) → 8π L/n (constant in s) and A(g) → 8π/n, so
the energy equality becomes ∫₀¹ p(s) ds = 1/L (the support's (1 − e^{−L})/L plus the tail's
e^{−L}/L).

Two independent solvers:

1. LP (scipy.optimize.linprog, HiGHS): for each cutoff on a grid, the discrete minimax LP on
   ≥ 4000 points in s (uniform ∪ Chebyshev) with the tail bound t ≥ u0ⁿ (the exact max of the
   target below u0, uⁿ being increasing). Imposing |p − g| ≤ t and p ≥ 0 only at the points
   relaxes the continuous problem, so each LP value is a LOWER bound on the best error at
   that cutoff. The cutoff grid is geometric in L = n(1 − u0) from 0.02 to min(n, 60) plus
   u0 = 0 — far beyond fitkit's scan (g from 0.8 to 1e-14 of its peak, L ≈ 0.22…32) — and
   the minimum is refined by a local grid of 41 cutoffs within ±1 coarse step.
2. Degree 2 only, no LP: p = a s + b s² with p(0) = 0; the energy equality fixes
   b = (A − a W₁)/W₂, and p ≥ 0 on [0, 1] ⇔ a ≥ 0 and a + b ≥ 0 (p/s is linear). This leaves
   (cutoff, a): for each cutoff the error is convex in a (a max of |affine in a|), so a grid
   of a plus golden-section refinement finds its minimum; the error of the resulting actual
   polynomial is evaluated on 20 001 points plus the exact tail, i.e. a (near-)UPPER bound.

Lower bound (1) and realised solution (2) agreeing to ~1e-5 settles degree 2.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np
from scipy.optimize import linprog

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

EXPONENTS = (1, 2, 5, 10, 30, 100, 300, 1000)
LIMIT = math.inf
C1_EXPONENTS = (1, 1000, LIMIT)
A_SQRT = 1.0 / math.sqrt(2.0)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)


def lp_points(count: int = 2001) -> np.ndarray:
    """Points in s ∈ [0, 1]: uniform ∪ Chebyshev-clustered (≈ 2·count − 3 points)."""
    x = np.linspace(0.0, 1.0, count)
    return np.unique(np.concatenate([x, 0.5 - 0.5 * np.cos(math.pi * x)]))


class Problem:
    """Target uⁿ (or its large-n limit) at one cutoff, reduced to s ∈ [0, 1].

    Cutoff given as L = n(1 − u0) (u0 = 1 − L/n); for n = ∞ the limit problem.
    Attributes: ``tail`` (max target below u0), ``weights`` wₖ and ``energy`` A with the
    energy equality Σ cₖ wₖ = A, and ``target(s)``.
    """

    def __init__(self, n: float, L: float):
        self.n, self.L = n, L
        if math.isinf(n):
            self.u0 = None
            self.tail = math.exp(-L)
            self.energy = 1.0 / L
            self._w = lambda k: 1.0 / (k + 1.0)
        else:
            u0 = max(1.0 - L / n, 0.0)
            self.u0 = u0
            self.tail = u0**n if u0 > 0 else 0.0
            a = A_SQRT
            self.energy = 8 * math.pi * (2 * (1 - a ** (n + 4)) / (n + 4) - (1 - a ** (n + 2)) / (n + 2))
            lo = max(u0, A_SQRT)
            uq = lo + (1.0 - lo) * 0.5 * (_GL_X + 1.0)
            wq = 0.5 * (1.0 - lo) * _GL_W * 8 * math.pi * (2 * uq**3 - uq)
            sq = (uq - u0) / (1.0 - u0)
            self._w = lambda k: float(np.sum(wq * sq**k))

    def weights(self, degree: int) -> np.ndarray:
        return np.array([self._w(k) for k in range(degree + 1)])

    def target(self, s):
        s = np.asarray(s, float)
        if self.u0 is None:
            return np.exp(-self.L * (1.0 - s))
        u = self.u0 + (1.0 - self.u0) * s
        return u**self.n


def lp_value(prob: Problem, degree: int, s: np.ndarray, *, c1: bool = False):
    """Discrete minimax LP at one cutoff → (t, coefficients c₀…c_d) or (inf, None): a lower bound."""
    first = 2 if c1 else 1
    k = np.arange(first, degree + 1)
    V = s[:, None] ** k
    g = prob.target(s)
    one = np.ones((s.size, 1))
    zero = np.zeros((s.size, 1))
    A_ub = np.vstack([np.hstack([V, -one]), np.hstack([-V, -one]), np.hstack([-V, zero])])
    b_ub = np.concatenate([g, -g, np.zeros(s.size)])
    w = prob.weights(degree)[first:]
    cost = np.zeros(k.size + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=np.append(w / prob.energy, 0.0)[None, :], b_eq=[1.0],
                  bounds=[(None, None)] * k.size + [(prob.tail, None)], method="highs")
    if res.status != 0:
        return math.inf, None
    c = np.zeros(degree + 1)
    c[first:] = res.x[:-1]
    return float(res.x[-1]), c


def true_error(prob: Problem, coeffs, dense: np.ndarray) -> float:
    """Max error of a polynomial on a dense grid in s plus the exact tail."""
    p = np.polynomial.polynomial.polyval(dense, coeffs)
    return max(prob.tail, float(np.max(np.abs(p - prob.target(dense)))))


def cutoff_grid(n: float, count: int) -> np.ndarray:
    hi = 60.0 if math.isinf(n) else min(float(n), 60.0)
    L = np.geomspace(0.02, hi, count)
    if not math.isinf(n) and n <= 60.0:
        L[-1] = float(n)  # u0 = 0 exactly
    return L


def scan(n: float, degree: int, count: int, s: np.ndarray, *, c1: bool = False):
    """LP lower bound over a cutoff grid + local refinement → dict."""
    L = cutoff_grid(n, count)
    vals = np.array([lp_value(Problem(n, x), degree, s, c1=c1)[0] for x in L])
    i = int(np.argmin(vals))
    finite = np.isfinite(vals)
    v = vals[finite]
    # strict local minima of the coarse curve (interior), ignoring flat plateaus at 0
    inner = (v[1:-1] < v[:-2]) & (v[1:-1] < v[2:]) & (v[1:-1] > 1e-9)
    step = float(np.diff(np.log(L)).max())
    # two refinement levels of 41 cutoffs within ±1 step of the current minimum (the curve
    # has a kink at its minimum, so a coarse grid alone overestimates it)
    best_L, best, grid = float(L[i]), float(vals[i]), L
    for _ in range(2):
        j = int(np.argmin(np.abs(grid - best_L)))
        Lf = np.geomspace(grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)], 41)
        fine = np.array([lp_value(Problem(n, x), degree, s, c1=c1)[0] for x in Lf])
        if fine.min() < best:
            best_L, best = float(Lf[int(np.argmin(fine))]), float(fine.min())
        grid = Lf
    # the LP solution at the best cutoff, measured continuously (upper bound at that cutoff)
    prob = Problem(n, best_L)
    t, c = lp_value(prob, degree, s, c1=c1)
    dense = np.linspace(0.0, 1.0, 20001)
    pmin = float(np.min(np.polynomial.polynomial.polyval(dense, c))) if c is not None else math.nan
    return {"L": best_L, "lower": best, "coarse": float(vals[i]), "realised": true_error(prob, c, dense),
            "pmin": pmin, "local_minima": int(inner.sum()), "step_lnL": step,
            "fine_step_lnL": float(np.log(Lf[1] / Lf[0])),}


def brute_deg2(n: float, count: int):
    """Degree 2 without an LP: grid over the cutoff × golden search over a (docstring)."""
    dense = np.linspace(0.0, 1.0, 20001)
    d2 = dense**2

    def err_a(prob, w, a):
        b = (prob.energy - a * w[1]) / w[2]
        if a < 0 or a + b < -1e-15:
            return math.inf
        return max(prob.tail, float(np.max(np.abs(a * dense + b * d2 - prob.g))))

    def best_a(x):
        prob = Problem(n, x)
        prob.g = prob.target(dense)
        w = prob.weights(2)
        a_max = prob.energy / (w[1] - w[2])  # a + b ≥ 0 ⇔ a ≤ A/(W₁ − W₂)
        a_grid = np.linspace(0.0, a_max, 65)
        e = np.array([err_a(prob, w, a) for a in a_grid])
        i = int(np.argmin(e))
        lo, hi = a_grid[max(i - 1, 0)], a_grid[min(i + 1, a_grid.size - 1)]
        r = (math.sqrt(5) - 1) / 2
        for _ in range(40):
            m1, m2 = hi - r * (hi - lo), lo + r * (hi - lo)
            if err_a(prob, w, m1) <= err_a(prob, w, m2):
                hi = m2
            else:
                lo = m1
        a = 0.5 * (lo + hi)
        return min(err_a(prob, w, a), e[i]), (a if err_a(prob, w, a) <= e[i] else a_grid[i])

    L = cutoff_grid(n, count)
    vals = np.array([best_a(x)[0] for x in L])
    i = int(np.argmin(vals))
    best_L, best, grid = float(L[i]), float(vals[i]), L
    for _ in range(2):  # two refinement levels, as in scan()
        j = int(np.argmin(np.abs(grid - best_L)))
        Lf = np.geomspace(grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)], 41)
        fine = np.array([best_a(x)[0] for x in Lf])
        if fine.min() <= best:
            best_L, best = float(Lf[int(np.argmin(fine))]), float(fine.min())
        grid = Lf
    return {"L": best_L, "error": best, "a": float(best_a(best_L)[1])}


def fitkit_errors(degree: int, c1: bool = False, exponents=EXPONENTS):
    import jax

    jax.config.update("jax_enable_x64", True)
    import fitkit

    out = {}
    for n in exponents:
        a = fitkit.approximate(("blinn", float(n)), degree, c1=c1)
        out[n] = (a.metrics.max_error, n * (1.0 - a.cutoff))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="120 cutoffs instead of 420/160")
    ap.add_argument("--degrees", default="2,3,4,5")
    ap.add_argument("--exponents", default=",".join(map(str, EXPONENTS)),
                    help="finite n to scan (the limit n = ∞ is always added; keep 1 and 1000 for the C¹ rows)")
    ap.add_argument("--no-fitkit", action="store_true")
    args = ap.parse_args(argv)
    exponents = tuple(int(x) for x in args.exponents.split(","))
    degrees = [int(d) for d in args.degrees.split(",")]
    s = lp_points(2001)
    print(f"LP points in s: {s.size}; exponents {exponents} and n = ∞ (limit)", flush=True)
    t0 = time.time()
    rows, fk_all = {}, {}
    for k in degrees:
        count = 120 if args.quick else (420 if k == 2 else 160)
        fk = fk_all[k] = {} if args.no_fitkit else fitkit_errors(k, exponents=exponents)
        for n in exponents + (LIMIT,):
            r = scan(n, k, count, s)
            rows[(k, n)] = r
            fkn = fk.get(n, (math.nan, math.nan))
            print(f"deg {k} n={n:>6}: LP lower bound {r['lower']:.5%} at L={r['L']:.4f} "
                  f"(coarse {r['coarse']:.5%}, realised {r['realised']:.5%}, min p {r['pmin']:.1e}; "
                  f"{count} cutoffs, Δln L ≤ {r['step_lnL']:.4f}, refined {r['fine_step_lnL']:.5f}, "
                  f"{r['local_minima']} interior local min) | fitkit {fkn[0]:.5%} at L={fkn[1]:.4f} "
                  f"| gap {100 * (fkn[0] - r['lower']):+.4f} pp  ({time.time() - t0:.0f}s)", flush=True)
    if 2 in degrees:
        for n in exponents + (LIMIT,):
            b = brute_deg2(n, 420 if not args.quick else 120)
            print(f"deg 2 brute force n={n:>6}: {b['error']:.5%} at L={b['L']:.4f}, a = p'(0) = {b['a']:.3e} "
                  f"| LP {rows[(2, n)]['lower']:.5%}  ({time.time() - t0:.0f}s)", flush=True)
    print("C¹ (p'(0) = 0 too):", flush=True)
    for k in degrees:
        fk = {} if args.no_fitkit else fitkit_errors(k, c1=True, exponents=C1_EXPONENTS[:-1])
        for n in C1_EXPONENTS:
            r = scan(n, k, 120 if args.quick else 160, s, c1=True)
            rows[(k, n, "c1")] = r
            fkn = fk.get(n, (math.nan, math.nan))
            print(f"deg {k} C¹ n={n:>6}: LP lower bound {r['lower']:.5%} at L={r['L']:.4f} "
                  f"(C⁰ {rows[(k, n)]['lower']:.5%}) | fitkit c1=True {fkn[0]:.5%}  ({time.time() - t0:.0f}s)",
                  flush=True)
    print("\n| degree | fitkit, worst n ∈ {1…1000} | LP lower bound, worst n ∈ {1…1000} | LP lower bound, n → ∞ (L*) "
          "| C¹ LP lower bound, n = 1 / 1000 / ∞ | issue bound |")
    print("|---|---|---|---|---|---|")
    bound = {2: "6 %", 3: "2 %", 4: "0.9 %", 5: "0.3 %"}
    for k in degrees:
        lim = rows[(k, LIMIT)]
        fkw = max((v[0] for v in fk_all[k].values()), default=math.nan)
        lpw = max(rows[(k, n)]["lower"] for n in exponents)
        c1 = " / ".join(f"{rows[(k, n, 'c1')]['lower']:.3%}" for n in (1, 1000, LIMIT))
        print(f"| {k} | {fkw:.3%} | {lpw:.3%} | {lim['lower']:.3%} (L* = {lim['L']:.3f}) | {c1} "
              f"| {bound.get(k, '–')} |")
    print(f"done in {time.time() - t0:.0f}s")


if __name__ == "__main__":
    main()
