"""HLSL exporter: an includable snippet defining ``float3 NAME_eval(float3 wi, float3 wo)``."""

from __future__ import annotations

from ._codegen import generate
from ._dialect import Dialect
from ._glsl import _shader_text
from ._sampling_code import generate_sampling

HLSL = Dialect(
    language="HLSL",
    functions={"pow": "pow", "sqrt": "sqrt", "min": "min", "max": "max", "acos": "acos", "cos": "cos", "sin": "sin", "exp": "exp",
               "log": "log", "abs": "abs"},
    literal_suffix="f",
    array="static const float {name}[{n}] = {{ {values} }};",
    read_component="{vec}.{axis}",
)


def export_hlsl(model, name: str = "fitkit_brdf") -> str:
    """HLSL snippet (no entry point; SM 4+), any stage."""
    consts, body, outs, desc = generate(model, HLSL, name)
    return _shader_text(name, consts, body, outs, desc, "float3", "HLSL", generate_sampling(model, HLSL, name))
