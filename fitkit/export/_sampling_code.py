"""Importance-sampling code for the exporters: ``NAME_pdf`` and ``NAME_sample`` next to ``NAME_eval``.

The generated code is the float32 transcription of fitkit's JAX samplers (``fitkit/_lobes/*.py``,
``sample``/``pdf``; conventions in ``fitkit._lobes._sampling`` and docs/export.md), statement for statement:

* the lobe is chosen with the first uniform number in proportion to q_l = mean RGB weight × the lobe's albedo
  estimate at wi (``AbstractLobe.sampling_weight``: folded here in float64 as a constant, times Schlick's
  F(cos θi) for a Fresnel term), as ``fitkit.Model.sample`` does;
* the direction comes from the other two, by the chosen lobe's sampler; a polynomial CDF is inverted by
  :data:`CDF_STEPS` bisection steps (float32 has 24 bits: the bracket is then below its resolution);
* ``NAME_pdf`` is the mixture Σ q_l pdf_l / Σ q_l, 0 when wo is at or below the horizon; ``NAME_sample``
  returns it and writes the weight f · cos θo / pdf per channel (0 for a direction below the horizon, which a
  renderer discards).

References: Walter et al. (2007) eqs. 14, 28–29; Heitz (2018), JCGT 7(4) listing 1; Heitz & d'Eon (2014);
Duff et al. (2017), JCGT 6(1) listing 3; Lafortune & Willems (1994); Veach (1997) §9.2.4; Pharr & Humphreys,
PBRT 2nd ed. §14.5; Pharr, Jakob & Humphreys, PBRT 4th ed. §A.5.3.
"""

from __future__ import annotations

import math
import re

import numpy as np

from .._lobes import (
    GGX,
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
from ._codegen import _int_pow
from ._dialect import Emitter, as_model, f64, rgb_weights

#: bisection steps of the exported polynomial CDF inversion (2⁻²⁴: float32's resolution on [0, 1])
CDF_STEPS = 24
_TWO_PI = 2.0 * math.pi


def _horner(arr: str, n: int, s: str) -> str:
    expr = f"{arr}[{n - 1}]"
    for k in range(n - 2, -1, -1):
        expr = f"({expr}) * {s} + {arr}[{k}]"
    return expr


def _base(lobe):
    """(base lobe, constant factor of Scaled wrappers, f0 of each Fresnel wrapper)."""
    scale, f0s = 1.0, []
    while isinstance(lobe, (SchlickFresnel, Scaled)):
        if isinstance(lobe, Scaled):
            scale *= float(f64(lobe.scale))
        else:
            f0s.append(float(f64(lobe.f0)))
        lobe = lobe.lobe
    return lobe, scale, f0s


def _albedo_estimate(base) -> float:
    """The base lobe's ``sampling_weight`` (constant in wi): its closed-form normal albedo, else 1."""
    try:
        return float(f64(base.normal_albedo()))
    except TypeError:
        return 1.0


def _fresnel(e: Emitter, f0: float, cos: str) -> str:
    d = e.d
    m = e.local(f"{d.fn('min')}({d.fn('max')}({d.lit(1.0)} - {cos}, {d.lit(0.0)}), {d.lit(1.0)})")
    return e.local(f"{d.lit(f0)} + {d.lit(1.0 - f0)} * ({m} * {m}) * ({m} * {m}) * {m}")


# --- pdf of each base lobe (inputs ix iy iz, ox oy oz; the upper halfway vector hx hy hz, j4 = 1/(4|wi·h|)) --

def _pdf_power(e, n, need):
    need.add("h")
    d = e.d
    k = e.uid()
    arr = e.const_array(f"q{k}", [(n + 1.0) / _TWO_PI, n], "sampling: {(n + 1)/(2 pi), n}, pdf_h = c0 (N.H)^n")
    return e.local(f"{arr}[0] * {d.fn('pow')}({d.fn('max')}(hz, {d.lit(0.0)}), {arr}[1]) * j4")


def _pdf_of(base, e: Emitter, need: set) -> str:
    d = e.d
    zero = d.lit(0.0)
    if isinstance(base, Lambert):
        return e.local(f"oz * {d.lit(1.0 / math.pi)}")
    if isinstance(base, Lyon):
        need.add("h")
        u0, s_lo, p_lo, p_hi = (float(f64(x)) for x in base._support())
        k = e.uid()
        arr = e.const_array(f"q{k}", [1.0 / (_TWO_PI * (1.0 - u0) * (p_hi - p_lo))],
                            f"sampling: Lyon(gamma={base.gamma}) 1/(2 pi (1 - u0)(P(1) - P(s_lo))), pdf_h = s^gamma "
                            f"times that, u0 = {u0!r}")
        s = e.local(f"(hz - {d.lit(u0)}) * {d.lit(1.0 / (1.0 - u0))}")
        return e.local(f"({s} >= {d.lit(s_lo)}) ? {arr}[0] * {_int_pow(s, base.gamma)} * j4 : {zero}")
    if isinstance(base, (BlinnPhong, Schlick)):
        return _pdf_power(e, float(f64(base.n)), need)
    if isinstance(base, Phong):
        n = float(f64(base.n))
        k = e.uid()
        arr = e.const_array(f"q{k}", [(n + 1.0) / _TWO_PI, n], "sampling: {(n + 1)/(2 pi), n}, about the mirror")
        rv = e.local("-ix * ox - iy * oy + iz * oz")
        return e.local(f"{arr}[0] * {d.fn('pow')}({d.fn('max')}({rv}, {zero}), {arr}[1])")
    if isinstance(base, PolyNDF):
        need.add("h")
        c, u0 = f64(base.coeffs), float(f64(base.cutoff))
        z = float(poly_ndf_normalization(c, u0))
        k = e.uid()
        arr = e.const_array(f"q{k}", c / z, f"sampling: PolyNDF c_k / Z, Z = {z!r}; pdf_h = D(h) N.H, u0 = {u0!r}")
        s = e.local(f"(hz - {d.lit(u0)}) * {d.lit(1.0 / (1.0 - u0))}")
        return e.local(f"(hz >= {d.lit(u0)}) ? {d.fn('max')}({_horner(arr, c.size, s)}, {zero}) * hz * j4 : {zero}")
    if isinstance(base, AbstractPolynomialLobe):
        need.add("h")
        c, u0 = f64(base.power_coeffs()), float(f64(base.support_cutoff()))
        total = _TWO_PI * (1.0 - u0) * float(np.sum(c / np.arange(1, c.size + 1)))
        if not total > 0:
            raise ValueError(f"{type(base).__name__}: the polynomial integrates to {total} over its support; "
                             "it cannot be sampled")
        k = e.uid()
        arr = e.const_array(f"q{k}", c / total, f"sampling: c_k / (2 pi (1 - u0) I), pdf_h = p(s) / that, "
                                                f"u0 = {u0!r}")
        s = e.local(f"(hz - {d.lit(u0)}) * {d.lit(1.0 / (1.0 - u0))}")
        return e.local(f"(hz >= {d.lit(u0)}) ? {d.fn('max')}({_horner(arr, c.size, s)}, {zero}) * j4 : {zero}")
    if isinstance(base, GGX):
        need.add("h")
        a = float(f64(base.alpha))
        k = e.uid()
        arr = e.const_array(f"q{k}", [a * a, a * a / math.pi], f"sampling: GGX(alpha={a!r}) {{alpha^2, alpha^2/pi}}, "
                                                               "visible normals")
        one = d.lit(1.0)
        tan2 = e.local(f"{d.fn('max')}({one} - iz * iz, {zero}) / (iz * iz)")
        g1 = e.local(f"{one} / ({one} + {d.lit(0.5)} * ({d.fn('sqrt')}({one} + {arr}[0] * {tan2}) - {one}))")
        t = e.local(f"{arr}[0] * hz * hz + hx * hx + hy * hy")
        dih = e.local("ix * hx + iy * hy + iz * hz")
        return e.local(f"({dih} > {zero}) ? {g1} * {arr}[1] / ({t} * {t}) / ({d.lit(4.0)} * iz) : {zero}")
    if isinstance(base, Beckmann):
        need.add("h")
        a = float(f64(base.alpha))
        k = e.uid()
        arr = e.const_array(f"q{k}", [1.0 / (a * a), 1.0 / (math.pi * a * a)],
                            f"sampling: Beckmann(alpha={a!r}) {{1/alpha^2, 1/(pi alpha^2)}}, pdf_h = D(h) N.H")
        hz2 = e.local(f"{d.fn('max')}(hz * hz, {d.lit(1e-30)})")
        return e.local(f"(hz > {zero}) ? {arr}[1] * {d.fn('exp')}(-(hx * hx + hy * hy) / {hz2} * {arr}[0]) "
                       f"/ ({hz2} * hz) * j4 : {zero}")
    raise TypeError(f"export: no sampler for lobe type {type(base).__name__}")


# --- the sampled direction of each base lobe (inputs ix iy iz and u1, u2; writes ox oy oz) ------------------

def _mirror(e: Emitter, ct: str, phi: str) -> list[str]:
    d = e.d
    st = e.local(f"{d.fn('sqrt')}({d.fn('max')}({d.lit(1.0)} - {ct} * {ct}, {d.lit(0.0)}))")
    hx = e.local(f"{st} * {d.fn('cos')}({phi})")
    hy = e.local(f"{st} * {d.fn('sin')}({phi})")
    return _reflect(e, hx, hy, ct)


def _reflect(e: Emitter, hx: str, hy: str, hz: str) -> list[str]:
    dd = e.local(f"{e.d.lit(2.0)} * (ix * {hx} + iy * {hy} + iz * {hz})")
    return [f"{dd} * {hx} - ix", f"{dd} * {hy} - iy", f"{dd} * {hz} - iz"]


def _bisection(e: Emitter, arr: str, n: int, target: str) -> str:
    """s with s·Σ icoeffs_k s^k = target on [0, 1], by CDF_STEPS bisection steps."""
    d = e.d
    lo, hi = f"t{e.uid()}", f"t{e.uid()}"
    e.lines += [f"float {lo} = {d.lit(0.0)};", f"float {hi} = {d.lit(1.0)};",
                f"for (int k = 0; k < {CDF_STEPS}; ++k) {{",
                f"    float mid = {d.lit(0.5)} * ({lo} + {hi});",
                f"    if (mid * ({_horner(arr, n, 'mid')}) < {target}) {{ {lo} = mid; }} else {{ {hi} = mid; }}",
                "}"]
    return e.local(f"{d.lit(0.5)} * ({lo} + {hi})")


def _sample_of(base, e: Emitter) -> list[str]:
    d = e.d
    one, zero = d.lit(1.0), d.lit(0.0)
    phi = e.local(f"{d.lit(_TWO_PI)} * u2")
    if isinstance(base, Lambert):
        r = e.local(f"{d.fn('sqrt')}(u1)")
        return [f"{r} * {d.fn('cos')}({phi})", f"{r} * {d.fn('sin')}({phi})",
                f"{d.fn('sqrt')}({d.fn('max')}({one} - u1, {zero}))"]
    if isinstance(base, Lyon):
        u0, s_lo, p_lo, p_hi = (float(f64(x)) for x in base._support())
        ic = np.zeros(base.gamma + 1)
        ic[-1] = 1.0 / (base.gamma + 1.0)
        k = e.uid()
        arr = e.const_array(f"q{k}", ic, f"sampling: Lyon(gamma={base.gamma}) profile integral s^(gamma+1)/(gamma+1)")
        s = _bisection(e, arr, ic.size, f"({d.lit(p_lo)} + u1 * {d.lit(p_hi - p_lo)})")
        return _mirror(e, e.local(f"{d.lit(u0)} + {d.lit(1.0 - u0)} * {s}"), phi)
    if isinstance(base, (BlinnPhong, Schlick)):
        n = float(f64(base.n))
        return _mirror(e, e.local(f"{d.fn('pow')}(u1, {d.lit(1.0 / (n + 1.0))})"), phi)
    if isinstance(base, Phong):
        n = float(f64(base.n))
        ct = e.local(f"{d.fn('pow')}(u1, {d.lit(1.0 / (n + 1.0))})")
        st = e.local(f"{d.fn('sqrt')}({d.fn('max')}({one} - {ct} * {ct}, {zero}))")
        lx, ly = e.local(f"{st} * {d.fn('cos')}({phi})"), e.local(f"{st} * {d.fn('sin')}({phi})")
        # the frame of r = (−ix, −iy, iz) (Duff et al. 2017, listing 3; r.z = iz > 0)
        a = e.local(f"-{one} / ({one} + iz)")
        b = e.local(f"ix * iy * {a}")
        return [f"({one} + ix * ix * {a}) * {lx} + {b} * {ly} - ix * {ct}",
                f"{b} * {lx} + ({one} + iy * iy * {a}) * {ly} - iy * {ct}",
                f"ix * {lx} + iy * {ly} + iz * {ct}"]
    if isinstance(base, (PolyNDF, AbstractPolynomialLobe)):
        if isinstance(base, PolyNDF):
            c, u0 = f64(base.coeffs), float(f64(base.cutoff))
            c = u0 * np.concatenate([c, [0.0]]) + (1.0 - u0) * np.concatenate([[0.0], c])  # p(s) (N·H)
        else:
            c, u0 = f64(base.power_coeffs()), float(f64(base.support_cutoff()))
        ic = c / np.arange(1, c.size + 1)
        k = e.uid()
        arr = e.const_array(f"q{k}", ic, f"sampling: c_k/(k + 1) of the density in s (its integral), u0 = {u0!r}")
        s = _bisection(e, arr, ic.size, f"u1 * {d.lit(float(np.sum(ic)))}")
        return _mirror(e, e.local(f"{d.lit(u0)} + {d.lit(1.0 - u0)} * {s}"), phi)
    if isinstance(base, Beckmann):
        a = float(f64(base.alpha))
        tan2 = e.local(f"-{d.lit(a * a)} * {d.fn('log')}({d.fn('max')}({one} - u1, {d.lit(1e-30)}))")
        return _mirror(e, e.local(f"{one} / {d.fn('sqrt')}({one} + {tan2})"), phi)
    if isinstance(base, GGX):
        a = d.lit(float(f64(base.alpha)))
        vx, vy = e.local(f"{a} * ix"), e.local(f"{a} * iy")
        vz = e.local(f"{d.fn('max')}(iz, {d.lit(1e-7)})")
        vl = e.local(f"{one} / {d.fn('sqrt')}({vx} * {vx} + {vy} * {vy} + {vz} * {vz})")
        vx, vy, vz = e.local(f"{vx} * {vl}"), e.local(f"{vy} * {vl}"), e.local(f"{vz} * {vl}")
        lensq = e.local(f"{vx} * {vx} + {vy} * {vy}")
        inv = e.local(f"({lensq} > {zero}) ? {one} / {d.fn('sqrt')}({lensq}) : {zero}")
        t1x = e.local(f"({lensq} > {zero}) ? -{vy} * {inv} : {one}")
        t1y = e.local(f"({lensq} > {zero}) ? {vx} * {inv} : {zero}")
        t2x, t2y, t2z = e.local(f"-{vz} * {t1y}"), e.local(f"{vz} * {t1x}"), e.local(f"{vx} * {t1y} - {vy} * {t1x}")
        r = e.local(f"{d.fn('sqrt')}(u1)")
        p1, p2 = e.local(f"{r} * {d.fn('cos')}({phi})"), e.local(f"{r} * {d.fn('sin')}({phi})")
        sh = e.local(f"{d.lit(0.5)} * ({one} + {vz})")
        p2 = e.local(f"({one} - {sh}) * {d.fn('sqrt')}({d.fn('max')}({one} - {p1} * {p1}, {zero})) + {sh} * {p2}")
        pz = e.local(f"{d.fn('sqrt')}({d.fn('max')}({one} - {p1} * {p1} - {p2} * {p2}, {zero}))")
        nx = e.local(f"{a} * ({p1} * {t1x} + {p2} * {t2x} + {pz} * {vx})")
        ny = e.local(f"{a} * ({p1} * {t1y} + {p2} * {t2y} + {pz} * {vy})")
        nz = e.local(f"{d.fn('max')}({p2} * {t2z} + {pz} * {vz}, {zero})")
        nl = e.local(f"{one} / {d.fn('sqrt')}({nx} * {nx} + {ny} * {ny} + {nz} * {nz})")
        return _reflect(e, e.local(f"{nx} * {nl}"), e.local(f"{ny} * {nl}"), e.local(f"{nz} * {nl}"))
    raise TypeError(f"export: no sampler for lobe type {type(base).__name__}")


def _probabilities(model, e: Emitter) -> list[str]:
    """The unnormalised lobe probabilities q_l at wi."""
    mean = np.maximum(rgb_weights(model).mean(axis=1), 0.0)
    out = []
    for lobe, m in zip(model.lobes, mean):
        base, scale, f0s = _base(lobe)
        q = e.d.lit(max(m * scale * _albedo_estimate(base), 0.0))
        for f0 in f0s:
            q = f"{q} * {_fresnel(e, f0, 'iz')}"
        out.append(e.local(q))
    return out


def generate_sampling(model, dialect, name: str):
    """(constants, pdf statements, pdf expression, sample statements, sampled (ox, oy, oz) expressions) of a
    model; the sample statements see u0, u1, u2 and the pdf ones ox, oy, oz (both see ix, iy, iz)."""
    model = as_model(model)
    d = dialect
    zero, one = d.lit(0.0), d.lit(1.0)
    # NAME_pdf
    L = len(model.lobes)
    e = Emitter(dialect, name)
    need: set = set()
    q = _probabilities(model, e) if L > 1 else []
    head = list(e.lines) + _uniform_fallback(q, d)
    e.lines = []
    pdfs = [_pdf_of(_base(lobe)[0], e, need) for lobe in model.lobes]
    halfway = []
    if "h" in need:
        halfway = [
            "float sx = ix + ox;", "float sy = iy + oy;", "float sz = iz + oz;",
            f"float sl = {d.fn('sqrt')}(sx * sx + sy * sy + sz * sz);",
            f"float sinv = (sl > {d.lit(1e-15)}) ? ((sz < {zero}) ? -{one} : {one}) / sl : {zero};",
            "float hx = sx * sinv;", "float hy = sy * sinv;",
            f"float hz = (sl > {d.lit(1e-15)}) ? sz * sinv : {one};",
            f"float dih = {d.fn('abs')}(ix * hx + iy * hy + iz * hz);",
            f"float j4 = (dih > {zero}) ? {d.lit(0.25)} / dih : {zero};",
        ]
    pdf_expr = pdfs[0] if L == 1 else f"({' + '.join(f'{a} * {b}' for a, b in zip(q, pdfs))}) / qsum"
    pdf_lines = _prune(head + halfway + e.lines, pdf_expr)
    consts = list(e.consts)
    # NAME_sample: the lobe from u0, the direction from u1, u2
    e2 = Emitter(dialect, name)
    e2._count = e._count  # distinct constant names from NAME_pdf's
    q2 = _probabilities(model, e2) if L > 1 else []
    lines = list(e2.lines) + _uniform_fallback(q2, d) + (["float pick = u0 * qsum;"] if L > 1 else []) + \
        [f"float ox = {zero};", f"float oy = {zero};", f"float oz = {one};"]
    acc = None
    for k, lobe in enumerate(model.lobes):
        e2.lines = []
        wo = _sample_of(_base(lobe)[0], e2)
        body = e2.lines + [f"ox = {wo[0]};", f"oy = {wo[1]};", f"oz = {wo[2]};"]
        if k < L - 1:
            acc = q2[k] if acc is None else f"{acc} + {q2[k]}"
        cond = "" if k == L - 1 else f"if (pick < {acc}) "
        lines.append(f"{'' if k == 0 else 'else '}{cond}{{")
        lines += ["    " + line for line in body]
        lines.append("}")
    consts += e2.consts
    return consts, pdf_lines, pdf_expr, lines


def _prune(lines: list[str], sink: str) -> list[str]:
    """The declarations ``float NAME = …;`` whose NAME nothing reads, removed (repeatedly): the shared halfway
    values a model's lobes do not all need (an unused variable fails ``gcc -Wall -Werror``)."""
    decl = re.compile(r"^float (\w+) = ")
    while True:
        text = "\n".join([*lines, sink])
        dead = [k for k, line in enumerate(lines) if (m := decl.match(line))
                and len(re.findall(rf"\b{m.group(1)}\b", text)) == 1]
        if not dead:
            return lines
        lines = [line for k, line in enumerate(lines) if k not in dead]


def _uniform_fallback(q, d) -> list[str]:
    """``qsum``, and every q_l = 1 where they are all zero (a model of zero weights): the lobes then share the
    samples equally, as ``fitkit.Model.lobe_probabilities`` does."""
    if not q:
        return []
    one = d.lit(1.0)
    return [f"float qsum = {' + '.join(q)};",
            f"if (!(qsum > {d.lit(0.0)})) {{ {' '.join(f'{v} = {one};' for v in q)} qsum = {d.lit(float(len(q)))}; }}"]
