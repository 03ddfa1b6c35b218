"""Per-lobe code emitters shared by the C, GLSL and HLSL exporters.

Every fitkit lobe is emitted as straight-line float32 code that computes the same
formula as its ``_eval`` (``fitkit/_lobes/*.py``), with three kinds of
algebraically exact rewrites chosen for float32 accuracy near the peak:

* ``w = 1 − N·H`` is computed without cancellation as
  (sₓ² + s_y²) / (|s| (|s| + s_z)), s = wi + wo (so N·H = s_z/|s| = 1 − w exactly);
  every halfway-vector lobe uses ``u = 1 − w`` and polynomial lobes use
  s = (u − u0)/(1 − u0) = 1 − w/(1 − u0).
* the GGX denominator (α² − 1)u² + 1 is (α² s_z² + sₓ² + s_y²)/|s|², a sum of
  positive terms (Walter et al. 2007, eq. 33, rearranged).
* constant factors (1/π, 1/4, the PolyNDF normalization Z, ``Scaled`` factors) are
  folded at export time in float64 into the baked coefficients or weights.

The three languages differ only in the dialect (type names, function names,
literal syntax, array declarations); the emitters produce the same statements for
all of them.

References
----------
Blinn (1977); Phong (1975); Schlick (1994), Graphics Gems IV and Computer Graphics
Forum 13(3) eq. 24; Lyon (1993), Apple TR 43; Cook & Torrance (1982); Walter et al.
(2007), EGSR; Heitz (2014), JCGT 3(2) eqs. 72, 99; Lyashenko, Romanyuk & Sysiuk (2010).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._door.names import check_name
from .._lobes import (
    GGX,
    AbstractLobe,
    AbstractPolynomialLobe,
    Beckmann,
    BlinnPhong,
    Lambert,
    Lyon,
    Phong,
    PolyNDF,
    Scaled,
    Schlick,
    SchlickFresnel,
)
from .._lobes._polynomial import poly_ndf_normalization
from .._lobes.poly_ndf import _T as _LAMBDA_T
from .._lobes.poly_ndf import _WT as _LAMBDA_W
from .._lobes.poly_ndf import LAMBDA_NODES as _LAMBDA_NODES
from ._dialect import Dialect, Emitter, as_model, f64, rgb_weights


def _horner(arr: str, n: int, s: str) -> str:
    expr = f"{arr}[{n - 1}]"
    for k in range(n - 2, -1, -1):
        expr = f"({expr}) * {s} + {arr}[{k}]" if k < n - 2 else f"{expr} * {s} + {arr}[{k}]"
    return expr


def _int_pow(base: str, n: int) -> str:
    """base**n by repeated multiplication (binary powering), n ≥ 1."""
    if n == 1:
        return base
    half = _int_pow(base, n // 2)
    sq = f"({half}) * ({half})" if n // 2 > 1 else f"{half} * {half}"
    return f"({sq}) * {base}" if n % 2 else sq


def _poly_s(e: Emitter, u0: float) -> tuple[str, str | None]:
    """The rescaled variable s and the support condition (None: whole hemisphere)."""
    if u0 == 0.0:
        e.need("u")
        return "u", None
    e.need("w")
    inv_delta = 1.0 / (1.0 - u0)
    s = e.local(f"{e.d.lit(1.0)} - w * {e.d.lit(inv_delta)}")
    return s, f"{s} >= {e.d.lit(0.0)}"


def emit_lambert(lobe, e: Emitter):
    return e.d.lit(1.0 / math.pi), 1.0


def emit_polynomial(lobe, e: Emitter):
    c = f64(lobe.power_coeffs())
    u0 = float(f64(lobe.support_cutoff()))
    k = e.uid()
    arr = e.const_array(f"p{k}", c, f"{type(lobe).__name__}: ascending coefficients of p(s), "
                        f"s = (N.H - u0)/(1 - u0), u0 = {u0!r}")
    s, cond = _poly_s(e, u0)
    p = _horner(arr, c.size, s)
    return e.local(p if cond is None else f"({cond}) ? ({p}) : {e.d.lit(0.0)}"), 1.0


def emit_blinn_phong(lobe, e: Emitter):
    e.need("u")
    k = e.uid()
    arr = e.const_array(f"p{k}", [f64(lobe.n)], "BlinnPhong: {n}, f = (N.H)^n")
    return e.local(f"(u > {e.d.lit(0.0)}) ? {e.d.fn('pow')}(u, {arr}[0]) : {e.d.lit(0.0)}"), 1.0


def emit_phong(lobe, e: Emitter):
    e.need("rv")
    k = e.uid()
    arr = e.const_array(f"p{k}", [f64(lobe.n)], "Phong: {n}, f = max(0, R.V)^n")
    return e.local(f"(rv > {e.d.lit(0.0)}) ? {e.d.fn('pow')}(rv, {arr}[0]) : {e.d.lit(0.0)}"), 1.0


def emit_schlick(lobe, e: Emitter):
    e.need("u", "w")
    k = e.uid()
    arr = e.const_array(f"p{k}", [f64(lobe.n)], "Schlick: {n}, f = u/(n - n u + u) = u/(n (1 - u) + u)")
    return e.local(f"u / ({arr}[0] * w + u)"), 1.0


def emit_lyon(lobe, e: Emitter):
    e.need("w")
    k = e.uid()
    n, g = float(f64(lobe.n)), int(lobe.gamma)
    arr = e.const_array(f"p{k}", [n / g], f"Lyon(gamma={g}): {{n/gamma}}, f = max(0, 1 - (n/gamma)(1 - N.H))^gamma")
    base = e.local(f"{e.d.fn('max')}({e.d.lit(1.0)} - {arr}[0] * w, {e.d.lit(0.0)})")
    return e.local(_int_pow(base, g)), 1.0


def _vcavity(e: Emitter) -> str:
    """Cook–Torrance's V-cavity G = min(1, 2 (N·H)(N·V)/(V·H), 2 (N·H)(N·L)/(L·H))."""
    e.need("u", "vho")
    mn = e.d.fn("min")
    two = e.d.lit(2.0)
    return e.local(f"{mn}({e.d.lit(1.0)}, {mn}({two} * u * oz / vho, {two} * u * iz / vho))")


def _masked(e: Emitter, d: str, masking: str, smith_lambda) -> str:
    """D G₂ / (4 cos_i cos_o) from ``d`` = D/4 (an expression), with G₂ by ``masking`` — the exporters' side of
    ``fitkit._lobes._microfacet.MASKINGS``: Cook–Torrance's V-cavity; ``smith``, the separable
    1/((1 + Λ(ωi))(1 + Λ(ωo))); ``correlated``, the height-correlated 1/(1 + Λ(ωi) + Λ(ωo)) (Heitz 2014, eqs. 98
    and 99). ``smith_lambda(c2)`` emits the lobe's Λ for the direction whose squared cosine is the shared value
    ``c2`` (``"ci2"`` or ``"co2"``) and returns its variable."""
    e.need("cico")
    if masking == "vcavity":
        return e.local(f"{d} * {_vcavity(e)} / cico")
    one = e.d.lit(1.0)
    lam_i, lam_o = smith_lambda("ci2"), smith_lambda("co2")
    if masking == "smith":
        return e.local(f"{d} / (({one} + {lam_i}) * ({one} + {lam_o}) * cico)")
    return e.local(f"{d} / (({one} + {lam_i} + {lam_o}) * cico)")


def _poly_ndf_lambda(e: Emitter, cos_var: str, coeffs: str, n: int, u0: float, z: float, nodes: str) -> str:
    """Smith's Λ of a polynomial NDF for the direction with cos θ = ``cos_var``: the quadrature of
    ``fitkit._lobes.poly_ndf.back_facing_area`` (the same nodes), as a loop."""
    d = e.d
    k = e.uid()
    lam, c, so, lo, span = (f"lam{k}", f"c{k}", f"so{k}", f"lo{k}", f"span{k}")
    one, zero = d.lit(1.0), d.lit(0.0)
    theta_c = math.acos(u0)
    inv_delta = 1.0 / (1.0 - u0)
    p = _horner(coeffs, n, f"s{k}")
    e.lines += [
        f"float {lam} = {zero};",
        f"float {c} = {d.fn('min')}({d.fn('max')}({cos_var}, {d.lit(1e-7)}), {d.lit(1.0 - 1e-7)});",
        f"float {so} = {d.fn('sqrt')}({one} - {c} * {c});",
        f"float {lo} = {d.lit(0.5 * math.pi)} - {d.fn('acos')}({c});",
        f"float {span} = {d.fn('max')}({d.lit(theta_c)} - {lo}, {zero});",
        f"for (int k{k} = 0; k{k} < {_LAMBDA_NODES}; ++k{k}) {{",
        f"    float t{k} = {nodes}[k{k}];",
        f"    float tm{k} = {lo} + {span} * t{k} * t{k};",
        f"    float cm{k} = {d.fn('cos')}(tm{k});",
        f"    float sm{k} = {d.fn('sin')}(tm{k});",
        f"    float a{k} = {c} * cm{k};",
        f"    float b{k} = {so} * sm{k};",
        f"    float x{k} = b{k} * b{k} - a{k} * a{k};",
        f"    float s{k} = (cm{k} - {d.lit(u0)}) * {d.lit(inv_delta)};",
        f"    if (x{k} > {d.lit(1e-12)} * b{k} * b{k} && s{k} >= {zero}) {{",
        f"        float az{k} = {d.lit(2.0)} * ({d.fn('sqrt')}(x{k}) - a{k} * {d.fn('acos')}(a{k} / b{k}));",
        f"        {lam} += {nodes}[{_LAMBDA_NODES} + k{k}] * {span} * {d.lit(2.0)} * t{k} * ({p}) * sm{k} * az{k};",
        "    }",
        "}",
        f"{lam} = {lam} / ({d.lit(z)} * {c});",
    ]
    return lam


def emit_poly_ndf(lobe, e: Emitter):
    c = f64(lobe.coeffs)
    u0 = float(f64(lobe.cutoff))
    z = float(poly_ndf_normalization(c, u0))
    if not z > 0:
        raise ValueError(f"PolyNDF(coeffs={c.tolist()}) has a non-positive normalization Z = {z}")
    k = e.uid()
    arr = e.const_array(
        f"p{k}", c / (4.0 * z),
        f"PolyNDF: c_k / (4 Z), Z = {z!r} (float64 closed form); D G / (4 cos_i cos_o), {lobe.masking} masking, "
        f"u0 = {u0!r}")
    s, cond = _poly_s(e, u0)
    p = _horner(arr, c.size, s)
    d4 = e.local(p if cond is None else f"({cond}) ? ({p}) : {e.d.lit(0.0)}")
    if lobe.masking == "vcavity":
        return _masked(e, d4, lobe.masking, None), 1.0  # the Smith Λ tables only where Λ is used
    raw = e.const_array(f"p{k}c", c, f"PolyNDF: ascending coefficients of p(s) (Smith Lambda), u0 = {u0!r}")
    nodes = e.const_array(f"p{k}q", np.concatenate([_LAMBDA_T, _LAMBDA_W]),
                          f"Smith Lambda quadrature: {_LAMBDA_NODES} nodes t_k, then weights")
    cosines = {"ci2": "iz", "co2": "oz"}
    return _masked(e, d4, lobe.masking,
                   lambda c2: _poly_ndf_lambda(e, cosines[c2], raw, c.size, u0, z, nodes)), 1.0


def emit_ggx(lobe, e: Emitter):
    a = float(f64(lobe.alpha))
    a2 = a * a
    e.need("sz", "sxy2", "len2")
    k = e.uid()
    arr = e.const_array(f"p{k}", [a2, a2 / (4.0 * math.pi)],
                        f"GGX(alpha={a!r}): {{alpha^2, alpha^2/(4 pi)}}; D G2 / (4 cos_i cos_o), "
                        f"{lobe.masking} masking")
    return ggx_expression(e, f"{arr}[0]", f"{arr}[1]", lobe.masking), 1.0


def ggx_expression(e: Emitter, a2: str, coef: str, masking: str) -> str:
    """GGX's D G₂ / (4 cos_i cos_o) from the expressions ``a2`` = α² and ``coef`` = α²/(4π) (baked constants, or
    a parameter-driven shader's values, ``_params_code``)."""
    e.need("sz", "sxy2", "len2")
    d = e.d
    one, zero, half = d.lit(1.0), d.lit(0.0), d.lit(0.5)
    t = e.local(f"({a2} * sz * sz + sxy2) / len2")
    d4 = e.local(f"{coef} / ({t} * {t})")

    def smith_lambda(c2):  # Λ = (√(1 + α² tan²θ) − 1)/2 (Heitz 2014, eq. 86)
        e.need(c2)
        tan2 = f"{d.fn('max')}({one} - {c2}, {zero}) / {c2}"
        return e.local(f"{half} * ({d.fn('sqrt')}({one} + {a2} * {tan2}) - {one})")

    return _masked(e, d4, masking, smith_lambda)


#: Abramowitz & Stegun (1964) 7.1.26: erfc(a) ≈ t(c1 + t(c2 + t(c3 + t(c4 + t c5)))) exp(−a²), t = 1/(1 + p a),
#: |error of erf| ≤ 1.5e-7 for a ≥ 0 (below float32's resolution of G = 1/(1 + Λ)); GLSL and HLSL have no erf.
_ERFC_P = 0.3275911
_ERFC_C = (0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429)


def _beckmann_lambda(e: Emitter, arr: str, c2: str) -> str:
    """Λ = exp(−a²)(1/(2√π a) − ½ P(t)) with a² = cos²θ/(α² sin²θ) (Walter et al. 2007, eq. 27; erfc by
    A&S 7.1.26, so the two terms share exp(−a²) and Λ → 0 at normal incidence without cancellation)."""
    d = e.d
    one = d.lit(1.0)
    e.need(c2)
    a2 = e.local(f"{c2} * {arr}[0] / {d.fn('max')}({one} - {c2}, {d.lit(1e-20)})")
    a = e.local(f"{d.fn('sqrt')}({a2})")
    t = e.local(f"{one} / ({one} + {d.lit(_ERFC_P)} * {a})")
    poly = f"{d.lit(_ERFC_C[4])}"
    for c in reversed(_ERFC_C[:4]):
        poly = f"{d.lit(c)} + {t} * ({poly})"
    return e.local(f"{d.fn('exp')}(-{a2}) * ({d.lit(0.5 / math.sqrt(math.pi))} / {a} - {d.lit(0.5)} * {t} * ({poly}))")


def emit_beckmann(lobe, e: Emitter):
    a = float(f64(lobe.alpha))
    e.need("sz", "sxy2")
    k = e.uid()
    arr = e.const_array(f"p{k}", [1.0 / (a * a), 1.0 / (4.0 * math.pi * a * a)],
                        f"Beckmann(alpha={a!r}): {{1/alpha^2, 1/(4 pi alpha^2)}}; D = exp(-q/alpha^2)(1 + q)^2/(pi "
                        f"alpha^2), q = tan^2 theta_h; D G2 / (4 cos_i cos_o), {lobe.masking} masking")
    d = e.d
    one = d.lit(1.0)
    q = e.local(f"{d.fn('min')}(sxy2 / {d.fn('max')}(sz * sz, {d.lit(1e-30)}), {d.lit(1e6)})")
    dq = e.local(f"{arr}[1] * {d.fn('exp')}(-{q} * {arr}[0]) * ({one} + {q}) * ({one} + {q})")
    return _masked(e, dq, lobe.masking, lambda c2: _beckmann_lambda(e, arr, c2)), 1.0


def emit_schlick_fresnel(lobe, e: Emitter):
    k = e.uid()
    arr = e.const_array(f"p{k}", [f64(lobe.f0)], "SchlickFresnel: {f0}, F = f0 + (1 - f0)(1 - wi.h)^5")
    fr = fresnel_factor(e, f"{arr}[0]")
    inner, scale = emit_lobe(lobe.lobe, e)
    return e.local(f"{fr} * {inner}"), scale


def fresnel_factor(e: Emitter, f0: str) -> str:
    """Schlick's F = f0 + (1 − f0)(1 − wi·h)⁵ (Schlick 1994, eq. 24) from the expression ``f0``."""
    e.need("vhi")
    d = e.d
    m = e.local(f"{d.fn('min')}({d.fn('max')}({d.lit(1.0)} - vhi, {d.lit(0.0)}), {d.lit(1.0)})")
    return e.local(f"{f0} + ({d.lit(1.0)} - {f0}) * ({m} * {m}) * ({m} * {m}) * {m}")


def emit_scaled(lobe, e: Emitter):
    inner, scale = emit_lobe(lobe.lobe, e)
    return inner, scale * float(f64(lobe.scale))


# Lobe type → emitter. Order matters only for subclasses (checked with isinstance).
EMITTERS = {
    Lambert: emit_lambert,
    BlinnPhong: emit_blinn_phong,
    Phong: emit_phong,
    Schlick: emit_schlick,
    Lyon: emit_lyon,
    PolyNDF: emit_poly_ndf,
    GGX: emit_ggx,
    Beckmann: emit_beckmann,
    SchlickFresnel: emit_schlick_fresnel,
    Scaled: emit_scaled,
    AbstractPolynomialLobe: emit_polynomial,
}


def emit_lobe(lobe: AbstractLobe, e: Emitter):
    """Emit one lobe: returns (expression, scale folded into the weights)."""
    for cls, fn in EMITTERS.items():
        if isinstance(lobe, cls):
            return fn(lobe, e)
    raise TypeError(
        f"export: no emitter for lobe type {type(lobe).__name__}; supported: "
        + ", ".join(c.__name__ for c in EMITTERS)
    )


def describe(lobe) -> str:
    """A one-line description of a lobe and its parameters, for generated comments."""
    parts = []
    for f in dataclasses.fields(lobe):
        v = getattr(lobe, f.name)
        if isinstance(v, AbstractLobe):
            parts.append(f"{f.name}={describe(v)}")
        elif isinstance(v, str | int):
            parts.append(f"{f.name}={v!r}")
        else:
            a = f64(v)
            parts.append(f"{f.name}={a.tolist()!r}")
    return f"{type(lobe).__name__}({', '.join(parts)})"


def generate(model, dialect: Dialect, name: str):
    """Emit the body of NAME_eval: returns (constants, statements, output expressions (3,), description)."""
    model = as_model(model)
    name = check_name(name)
    weights = rgb_weights(model)
    e = Emitter(dialect, name)
    terms = []
    for lobe in model.lobes:
        expr, scale = emit_lobe(lobe, e)
        terms.append((expr, scale))
    folded = weights * np.array([s for _, s in terms])[:, None]
    warr = e.const_array("weights", folded.reshape(-1),
                         "weights[3*l + c] = weight of lobe l in channel c (R, G, B), Scaled factors folded in")
    outs = []
    for c in range(3):
        outs.append(" + ".join(f"{warr}[{3 * l + c}] * {expr}" for l, (expr, _) in enumerate(terms)))
    body = e.shared_prologue(outs) + e.lines
    lines = [f" * lobe {l}: {describe(lobe)}" for l, lobe in enumerate(model.lobes)]
    return e.consts, body, outs, lines
