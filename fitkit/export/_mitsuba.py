"""Mitsuba 3 exporter: a Python module that registers the model as a BSDF plugin (eval, pdf, sample, eval_pdf).

The module is the same statements as the C header (``NAME_eval``, ``NAME_pdf``, ``NAME_sample``: the per-lobe
emitters of ``_codegen`` and ``_sampling_code``) in a Dr.Jit dialect, translated to Python by ``_drjit`` twice:
for Dr.Jit arrays (the JIT variants, ``llvm_ad_rgb``; ternaries and branches as ``dr.select``) and for Python
floats (``scalar_rgb``). It imports only ``drjit`` (and ``mitsuba`` in ``register``), not fitkit: it can be
shipped with a scene. Mitsuba's conventions (local shading frame, ``si.wi`` towards the viewer, ``eval``
multiplied by cos θo, ``sample`` returning f cos θo / pdf) are met in the plugin class; fitkit's models are
reciprocal, so f(si.wi, wo) is the model's f(wi, wo) with wi = ``si.wi``.
"""

from __future__ import annotations

from .._lobes import Lambert
from ._codegen import generate
from ._dialect import Dialect, as_model, version_text
from ._drjit import translate
from ._sampling_code import generate_sampling

DRJIT = Dialect(
    language="Dr.Jit (Python)",
    functions={"pow": "dr.power", "sqrt": "dr.sqrt", "min": "dr.minimum", "max": "dr.maximum", "acos": "dr.acos",
               "cos": "dr.cos", "sin": "dr.sin", "exp": "dr.exp", "log": "dr.log", "abs": "dr.abs"},
    literal_suffix="",
    array="{name} = ({values},)",
    read_component="{vec}.{axis}",
)

_COMPONENTS = {"ix": "wi.x", "iy": "wi.y", "iz": "wi.z", "ox": "wo.x", "oy": "wo.y", "oz": "wo.z"}


def _functions(name, body, outs, pdf_lines, pdf_expr, sample_lines, vector: bool) -> list[str]:
    tag = "v" if vector else "s"
    ind = "    "
    read_i = [f"float {k} = {v};" for k, v in _COMPONENTS.items() if k[0] == "i"]
    read_o = [f"float {k} = {v};" for k, v in _COMPONENTS.items() if k[0] == "o"]
    out_lines = [f"float _out{c} = {o};" for c, o in enumerate(outs)]
    pdf_all = [*read_i, *read_o, *pdf_lines, f"float _pdf = {pdf_expr};"]
    if vector:
        gate_eval = [f"{ind}valid = (wi.z > 0.0) & (wo.z > 0.0)"]
        ret_eval = [f"{ind}return (dr.select(valid, _out0, 0.0), dr.select(valid, _out1, 0.0), "
                    "dr.select(valid, _out2, 0.0))"]
        ret_pdf = [f"{ind}return dr.select(valid, _pdf, 0.0)"]
    else:
        gate_eval = [f"{ind}if not (wi.z > 0.0 and wo.z > 0.0):", f"{ind}{ind}return (0.0, 0.0, 0.0)"]
        ret_eval = [f"{ind}return (_out0, _out1, _out2)"]
        ret_pdf = [f"{ind}return _pdf"]
    return [
        f"def _eval_{tag}(wi, wo):",
        f'{ind}"""{name}_eval: the BRDF (1/sr) per R, G, B; 0 at or below the horizon."""',
        *gate_eval,
        *translate([*body, *out_lines], vector=vector),
        *ret_eval,
        "",
        "",
        f"def _pdf_{tag}(wi, wo):",
        f'{ind}"""{name}_pdf: the density in solid angle of the sampled wo; 0 at or below the horizon."""',
        *(gate_eval if vector else [gate_eval[0], f"{ind}{ind}return 0.0"]),
        *translate(pdf_all, vector=vector),
        *ret_pdf,
        "",
        "",
        f"def _sample_{tag}(wi, u0, u1, u2):",
        f'{ind}"""{name}_sample: the sampled direction wo (u0 chooses the lobe, u1 and u2 the direction)."""',
        *translate([*read_i, *sample_lines], vector=vector),
        f"{ind}return (ox, oy, oz)",
        "",
        "",
    ]


_PLUGIN = '''
def register(name: str = {name!r}) -> None:
    """Register the model with Mitsuba as the BSDF plugin ``name``; call it after ``mitsuba.set_variant``."""
    import mitsuba as mi

    vector = dr.is_array_v(mi.Float)
    evaluate, density, sample = (_eval_v, _pdf_v, _sample_v) if vector else (_eval_s, _pdf_s, _sample_s)
    flags = mi.BSDFFlags.{flag} | mi.BSDFFlags.FrontSide

    class FitkitBSDF(mi.BSDF):
        """{name}: a fitkit model (local frame, z = normal); reflection only, one component."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.m_components = [flags]
            self.m_flags = flags

        def eval(self, ctx, si, wo, active=True):
            f = evaluate(si.wi, wo)
            return dr.select(active, mi.Color3f(f[0], f[1], f[2]) * dr.maximum(wo.z, 0.0), 0.0)

        def pdf(self, ctx, si, wo, active=True):
            return dr.select(active, density(si.wi, wo), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            ox, oy, oz = sample(si.wi, sample1, sample2.x, sample2.y)
            wo = mi.Vector3f(ox, oy, oz)
            f = evaluate(si.wi, wo)
            p = density(si.wi, wo)
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = wo
            bs.pdf = p
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+flags)
            bs.sampled_component = mi.UInt32(0)
            ok = active & (si.wi.z > 0.0) & (oz > 0.0) & (p > 0.0)
            if vector:
                weight = dr.select(ok, mi.Color3f(f[0], f[1], f[2]) * (oz / dr.select(ok, p, 1.0)), 0.0)
            else:
                weight = mi.Color3f(f[0], f[1], f[2]) * (oz / p) if ok else mi.Color3f(0.0)
            return bs, weight

        def to_string(self):
            return "FitkitBSDF[{name}]"

    mi.register_bsdf(name, lambda props: FitkitBSDF(props))


def _not(m):
    return ~m if dr.is_array_v(m) else not m
'''


def export_mitsuba(model, name: str = "fitkit_brdf") -> str:
    """Python module registering ``model`` as the Mitsuba 3 BSDF plugin ``name`` (``register()``).

    Usage::

        import mitsuba as mi
        mi.set_variant("llvm_ad_rgb")      # or "scalar_rgb"
        import garnet                      # the written module
        garnet.register()                  # the plugin "garnet"
        bsdf = mi.load_dict({"type": "garnet"})

    Works in the JIT variants (Dr.Jit arrays) and in ``scalar_rgb`` (Python floats; slow, one Python call per
    ray). The float32 statements are the C header's (docs/export.md), so the plugin, the C, GLSL and HLSL code
    and fitkit's own evaluation agree to float32 rounding (tests/test_mitsuba.py).
    """
    model = as_model(model)
    consts, body, outs, desc = generate(model, DRJIT, name)
    s_consts, pdf_lines, pdf_expr, sample_lines = generate_sampling(model, DRJIT, name)
    diffuse = all(isinstance(lobe, Lambert) for lobe in model.lobes)
    text = [
        f'"""{name}: a fitkit reflectance model as a Mitsuba 3 BSDF plugin, generated by fitkit {version_text()}.',
        "Do not edit.",
        "",
        "    import mitsuba as mi",
        '    mi.set_variant("llvm_ad_rgb")   # or "scalar_rgb"',
        f"    import {name}",
        f'    {name}.register()               # the BSDF plugin "{name}"',
        f'    bsdf = mi.load_dict({{"type": "{name}"}})',
        "",
        "Local shading frame (z = normal), both directions pointing away from the surface; reflection only,",
        "0 at or below the horizon; the model's float32 statements, as in the C header fitkit writes.",
        "",
        *(line.lstrip(" *").rstrip() for line in desc),
        '"""',
        "",
        "import drjit as dr",
        "",
        *(c for c in consts + s_consts if not c.startswith("/*")),
        "",
        "",
        *_functions(name, body, outs, pdf_lines, pdf_expr, sample_lines, vector=True),
        *_functions(name, body, outs, pdf_lines, pdf_expr, sample_lines, vector=False),
    ]
    plugin = _PLUGIN.format(name=name, flag="DiffuseReflection" if diffuse else "GlossyReflection")
    return "\n".join(text).rstrip() + "\n\n" + plugin.lstrip("\n")
