"""Cost model of the lobe forms compared in issue 4: C sources, arithmetic counts, measured costs.

Every form is written as the same C function ``float lobe(float u, const float *p)``
of u = N·H and a parameter block (exponent or coefficients, cutoff, normalization),
so that the measured difference between two forms is the lobe and nothing else; the
dot product N·H is common to all forms and left out. ``benchmarks/bench_lobe_cost.py``
compiles these sources (gcc -O2, callgrind; nvcc for SASS) and stores the results in
``docs/tables/lobe_cost.json``, which :func:`load_costs` reads for the charts.
"""

from __future__ import annotations

import json
import pathlib

from .._validate import validate_method

POLY_DEGREES = (2, 3, 4, 5, 6)

#: Display labels of the forms.
LABELS = {
    "blinn_powf": "Blinn–Phong powf",
    "schlick": "Schlick rational",
    "lyon": "Lyon (γ=2)",
    "seed_quadratic": "seed cos-quadratic",
    "seed_cubic": "seed cos-cubic",
    **{f"poly{k}": f"PolyLobe deg {k}" for k in POLY_DEGREES},
}


def _poly_body(k: int) -> str:
    # p = [u0, 1/(1-u0), c0..ck, norm]
    acc = f"p[{2 + k}]"
    lines = ["    if (u < p[0]) return 0.0f;", "    float s = (u - p[0]) * p[1];", f"    float a = {acc};"]
    for j in range(k - 1, -1, -1):
        lines.append(f"    a = a * s + p[{2 + j}];")
    lines.append(f"    return p[{3 + k}] * a;")
    return "\n".join(lines)


#: C bodies of ``float lobe(float u, const float *p)``.
C_BODIES = {
    "blinn_powf": "    return p[1] * powf(fmaxf(u, 0.0f), p[0]);",
    "schlick": "    u = fmaxf(u, 0.0f);\n    return p[1] * u / (p[0] - p[0] * u + u);",
    "lyon": "    float t = fmaxf(1.0f - p[0] * (1.0f - u), 0.0f);\n    return p[1] * t * t;",
    "seed_quadratic": "    return p[3] * ((p[2] * u + p[1]) * u + p[0]);",
    "seed_cubic": "    return p[4] * (((p[3] * u + p[2]) * u + p[1]) * u + p[0]);",
    **{f"poly{k}": _poly_body(k) for k in POLY_DEGREES},
}

#: Parameter blocks used by the drivers (n = 100; values only matter for powf's path).
PARAMS = {
    "blinn_powf": [100.0, 0.33],
    "schlick": [100.0, 0.33],
    "lyon": [50.0, 0.33],
    "seed_quadratic": [0.1, -0.5, 1.2, 0.33],
    "seed_cubic": [0.1, -0.5, 1.2, 0.4, 0.33],
    **{f"poly{k}": [0.96, 25.0] + [0.0] + [0.5 / (j + 1) for j in range(1, k + 1)] + [0.33] for k in POLY_DEGREES},
}

#: Arithmetic by formula per evaluation: multiplies, adds/subs, divides, compares/selects, special (pow).
ARITHMETIC = {
    "blinn_powf": {"mul": 1, "add": 0, "div": 0, "cmp": 1, "special": 1},
    "schlick": {"mul": 2, "add": 2, "div": 1, "cmp": 1, "special": 0},
    "lyon": {"mul": 3, "add": 2, "div": 0, "cmp": 1, "special": 0},
    "seed_quadratic": {"mul": 3, "add": 2, "div": 0, "cmp": 0, "special": 0},
    "seed_cubic": {"mul": 4, "add": 3, "div": 0, "cmp": 0, "special": 0},
    **{f"poly{k}": {"mul": k + 2, "add": k + 1, "div": 0, "cmp": 1, "special": 0} for k in POLY_DEGREES},
}


def flop_count(form: str) -> int:
    """Operations by formula (pow counted as 1; see :data:`ARITHMETIC` for the split)."""
    return sum(ARITHMETIC[form].values())


def c_function(form: str, name: str = "lobe") -> str:
    """The C99 function of ``form``: ``float name(float u, const float *p)``."""
    validate_method(form, C_BODIES, "c_function", "form")
    return f"float {name}(float u, const float *p)\n{{\n{C_BODIES[form]}\n}}\n"


def default_cost_file() -> pathlib.Path:
    """``docs/tables/lobe_cost.json`` of the source tree this package lives in."""
    return pathlib.Path(__file__).resolve().parents[2] / "docs" / "tables" / "lobe_cost.json"


def load_costs(path=None, key: str = "callgrind") -> tuple[dict, str]:
    """(form → cost, axis label): measured costs from ``lobe_cost.json``, else the formula count.

    ``key`` is ``"callgrind"`` (x86-64 instructions per call), ``"sass"`` (SASS
    instructions, sm_90) or ``"flops"`` (by formula).
    """
    labels = {"callgrind": "x86-64 instructions per evaluation (gcc -O2, callgrind)",
              "sass": "SASS instructions (nvcc sm_90, cuobjdump)",
              "flops": "arithmetic operations by formula"}
    validate_method(key, labels, "load_costs", "key")
    if key != "flops":
        p = pathlib.Path(path) if path is not None else default_cost_file()
        if p.is_file():
            forms = json.loads(p.read_text(encoding="utf-8")).get("forms", {})
            costs = {f: v.get(key) for f, v in forms.items() if isinstance(v, dict) and v.get(key) is not None}
            if set(C_BODIES) <= set(costs):
                return costs, labels[key]
    return {f: flop_count(f) for f in C_BODIES}, labels["flops"]
