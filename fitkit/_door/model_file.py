"""A model file checked before anything is built from it: its size, its JSON, its fields, every lobe's type
and file form, every parameter's range and every weight (untrusted input, docs/formats.md).

:func:`read_model_document` reads a file bounded by :data:`MAX_FILE_BYTES`; :func:`check_model_dict` checks
the decoded document and returns it with the optional fields filled in, ready for
``fitkit._model_file.model_from_dict`` to build the lobes from. Errors are
``ValueError("<file>: field '<name>': expected …, found …")``.

:data:`FILE_FORMS` is each lobe type's form in a file, by the lobe class's name: its scalar, array and
static fields, the accepted range of each (wider than the fit's bounds, each bounding the work of
evaluating, integrating and exporting the lobe) and the defaults of fields older files leave out. Each
family record of ``fitkit._families`` reads its form here (tests/test_model_file.py checks the two name
the same types).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

from .spec_text import check_lobe_text, check_spec_text

SCHEMA = "fitkit.model"
VERSION = 1
NORMALIZATION = "raw-lobes"

#: Limits checked before anything is built from a model file; each bounds the work of loading, evaluating,
#: integrating and exporting the model, which grows with these sizes.
MAX_FILE_BYTES = 1 << 20
MAX_LOBES = 16
MAX_NESTING = 3  # SchlickFresnel / Scaled wrappers around a lobe
MAX_COEFFICIENTS = 13  # a polynomial of degree 12, the largest a spec can fit
MAX_EXPONENT = 1e6  # Phong, Blinn–Phong, Schlick, Lyon n (fits reach 1e5)
MAX_GAMMA = 16  # Lyon's integer γ (the generated code unrolls it)
FILE_ALPHA_RANGE = (1e-4, 10.0)  # microfacet roughness α (fits: 1e-3 … 2)


@dataclasses.dataclass(frozen=True)
class FileForm:
    """A lobe type's fields in a model file and what each accepts."""

    #: finite numbers, each in ``ranges`` when named there
    scalars: tuple = ()
    #: lists of 1 … MAX_COEFFICIENTS finite numbers
    arrays: tuple = ()
    #: fields passed as they are (integers in ``integers`` when named there; strings the lobe checks)
    static: tuple = ()
    ranges: dict = dataclasses.field(default_factory=dict)
    integers: dict = dataclasses.field(default_factory=dict)
    #: static fields a file may leave out (files written before the field existed), with their value then
    defaults: dict = dataclasses.field(default_factory=dict)
    #: a wrapper around a lobe (its document holds a ``"lobe"`` entry)
    wraps: bool = False


_EXPONENT = FileForm(("n",), ranges={"n": (0.0, MAX_EXPONENT)})
_MICROFACET = FileForm(("alpha",), static=("masking",), ranges={"alpha": FILE_ALPHA_RANGE},
                       defaults={"masking": "correlated"})

#: lobe type (the class name) → its form in a model file
FILE_FORMS = {
    "Lambert": FileForm(),
    "Phong": _EXPONENT,
    "BlinnPhong": _EXPONENT,
    "Schlick": _EXPONENT,
    "Lyon": FileForm(("n",), static=("gamma",), ranges={"n": (0.0, MAX_EXPONENT)},
                     integers={"gamma": (1, MAX_GAMMA)}),
    "CosQuadratic": FileForm(("x", "y", "z")),
    "CosCubic": FileForm(("a", "b", "c", "d")),
    "GGX": _MICROFACET,
    "Beckmann": _MICROFACET,
    "PolyLobe": FileForm(("cutoff",), ("coeffs",)),
    "PolyNDF": FileForm(("cutoff",), ("coeffs",), ("masking",)),
    "SchlickFresnel": FileForm(("f0",), ranges={"f0": (0.0, 1.0)}, wraps=True),
    "Scaled": FileForm(("scale",), ranges={"scale": (0.0, 1e6)}, wraps=True),
}


def _fail(where, field, expected, found):
    return ValueError(f"{where}: field '{field}': expected {expected}, found {found}")


def _finite(where, field, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(where, field, "a finite number", repr(value))
    return float(value)


def read_model_document(path) -> dict:
    """The decoded JSON of a model file, read bounded (a device or a huge file is not read whole)."""
    path = pathlib.Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read model file: {e}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ValueError(f"{path}: a model file is at most {MAX_FILE_BYTES} bytes; this one is larger")
    try:
        return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(f"non-finite {c}")))
    except ValueError as e:
        raise ValueError(f"{path}: not a valid JSON model file: {e}") from None
    except RecursionError:
        raise ValueError(f"{path}: not a valid model file: JSON nested too deeply") from None


def _check_lobe(d, where, field, depth=0) -> dict:
    if depth > MAX_NESTING:
        raise _fail(where, field, f"at most {MAX_NESTING} nested SchlickFresnel/Scaled wrappers", "more")
    if not isinstance(d, dict):
        raise _fail(where, field, "an object", type(d).__name__)
    name = d.get("type")
    if not isinstance(name, str) or name not in FILE_FORMS:
        raise _fail(where, f"{field}.type", f"one of {sorted(FILE_FORMS)}", repr(name)[:60])
    form = FILE_FORMS[name]
    params = d.get("params")
    if not isinstance(params, dict):
        raise _fail(where, f"{field}.params", "an object", type(params).__name__)
    params = {**{k: v for k, v in form.defaults.items() if k not in params}, **params}
    expected = {*form.scalars, *form.arrays, *form.static}
    if set(params) != expected:
        raise _fail(where, f"{field}.params", f"keys {sorted(expected)}", f"{sorted(params)[:20]}")
    checked = {}
    for k in form.scalars:
        value = _finite(where, f"{field}.params.{k}", params[k])
        lo, hi = form.ranges.get(k, (-math.inf, math.inf))
        if not lo <= value <= hi:
            raise _fail(where, f"{field}.params.{k}", f"a number in [{lo:g}, {hi:g}]", repr(value))
        checked[k] = value
    for k in form.arrays:
        v = params[k]
        if not isinstance(v, list) or not v or len(v) > MAX_COEFFICIENTS:
            raise _fail(where, f"{field}.params.{k}", f"a list of 1 … {MAX_COEFFICIENTS} numbers",
                        f"{len(v)} entries" if isinstance(v, list) else repr(v)[:60])
        checked[k] = [_finite(where, f"{field}.params.{k}[{i}]", x) for i, x in enumerate(v)]
    for k in form.static:
        value = params[k]
        if k in form.integers:
            lo, hi = form.integers[k]
            if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
                raise _fail(where, f"{field}.params.{k}", f"an integer in {lo} … {hi}", repr(value)[:60])
        elif not isinstance(value, str) or len(value) > 32:
            raise _fail(where, f"{field}.params.{k}", "a name of at most 32 characters", repr(value)[:60])
        checked[k] = value
    out = {"type": name, "params": checked}
    if form.wraps:
        out["lobe"] = _check_lobe(d.get("lobe"), where, f"{field}.lobe", depth + 1)
    return out


def check_model_dict(d, *, where: str = "<dict>") -> dict:
    """The checked document of a model (``schema``, ``lobes``, ``channels``, ``weights``, ``spec``) with the
    optional fields filled in; ValueError naming ``where`` and the field otherwise.

    Weights are finite and ≥ 0 (a negative weight makes a negative BRDF: no fitkit model has one); the spec,
    when present, passes the spec text check (its grammar is checked when the model is built).
    """
    if not isinstance(d, dict):
        raise _fail(where, "<root>", "a JSON object", type(d).__name__)
    if d.get("schema") != SCHEMA:
        raise _fail(where, "schema", repr(SCHEMA), repr(d.get("schema"))[:60])
    if d.get("version") != VERSION:
        raise _fail(where, "version", f"{VERSION} (this fitkit reads version {VERSION})", repr(d.get("version"))[:60])
    if d.get("normalization") != NORMALIZATION:
        raise _fail(where, "normalization", repr(NORMALIZATION), repr(d.get("normalization"))[:60])
    lobes = d.get("lobes")
    if not isinstance(lobes, list) or not lobes or len(lobes) > MAX_LOBES:
        raise _fail(where, "lobes", f"a list of 1 … {MAX_LOBES} lobes",
                    f"{len(lobes)} entries" if isinstance(lobes, list) else repr(lobes)[:60])
    lobes = [_check_lobe(x, where, f"lobes[{k}]") for k, x in enumerate(lobes)]
    channels = d.get("channels")
    if not isinstance(channels, list) or not channels or not all(isinstance(c, str) for c in channels):
        raise _fail(where, "channels", "a non-empty list of strings", repr(channels)[:60])
    weights = d.get("weights")
    if not isinstance(weights, list) or len(weights) != len(lobes):
        raise _fail(where, "weights", f"{len(lobes)} rows (one per lobe)", repr(weights)[:60])
    rows = []
    for k, row in enumerate(weights):
        if not isinstance(row, list) or len(row) != len(channels):
            raise _fail(where, f"weights[{k}]", f"{len(channels)} numbers (one per channel)", repr(row)[:60])
        rows.append([_finite(where, f"weights[{k}][{c}]", v) for c, v in enumerate(row)])
        for c, v in enumerate(rows[-1]):
            if v < 0:
                raise _fail(where, f"weights[{k}][{c}]", "a number ≥ 0", repr(v))
    spec = d.get("spec")
    if spec is not None:
        if not isinstance(spec, str):
            raise _fail(where, "spec", "a spec string or null", repr(spec)[:60])
        try:
            check_spec_text(spec)
        except ValueError as e:
            raise _fail(where, "spec", "a valid model spec", str(e)) from None
    return {**d, "lobes": lobes, "channels": list(channels), "weights": rows, "spec": spec}


def check_model_file(path) -> dict:
    """:func:`check_model_dict` of the file at ``path`` (errors name the file)."""
    return check_model_dict(read_model_document(path), where=str(path))


def is_model_file_argument(text) -> bool:
    """True when a command's lobe-or-model argument names a model file (ends in ``.json`` or is a file)
    rather than a lobe string such as ``blinn(100)``."""
    text = str(text)
    return text.endswith(".json") or pathlib.Path(text).is_file()


def check_brdf_argument(text) -> None:
    """A lobe-or-model argument checked before anything is built: the model file's document
    (:func:`check_model_file`) or the lobe string's text (``spec_text.check_lobe_text``)."""
    if is_model_file_argument(text):
        check_model_file(text)
    else:
        check_lobe_text(text)
