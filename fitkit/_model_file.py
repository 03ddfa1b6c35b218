"""Versioned JSON model files: ``fitkit.save_model`` / ``fitkit.load_model``.

Layout (schema ``fitkit.model``, version 1)::

    {"schema": "fitkit.model", "version": 1, "fitkit_version": "0.1.0",
     "spec": "lambert+blinn" | null,
     "channels": ["r", "g", "b"],
     "normalization": "raw-lobes",
     "lobes": [{"type": "Lambert", "params": {}},
               {"type": "BlinnPhong", "params": {"n": 100.0}}, ...],
     "weights": [[...C...], ...L rows...],
     "diagnostics": {...} | null, "source": "...", "source_hash": "sha256:..."}

Diagnostic numbers that are not finite (an infinite condition number, an infinite standard
error) are written as ``null``: JSON has no infinity.

``normalization = "raw-lobes"``: each lobe is the core's formula exactly as defined in
``fitkit._lobes`` (BlinnPhong is (N·H)ⁿ with no factor) and ``weights[l][c]`` carries
the whole per-channel scale, so f_c = Σ_l weights[l][c] · lobe_l. Nested lobes
(``SchlickFresnel``, ``Scaled``) hold a ``"lobe"`` entry. The loader checks every field
and raises ``ValueError("<file>: field '<name>': expected …, found …")``; no pickle,
no eval. Writes go through ``fitkit._atomic``.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from ._atomic import write_text
from ._families import FAMILIES, family_of_lobe
from ._lobes import Scaled, SchlickFresnel
from ._model import Model
from ._spec import parse_spec
from ._version import __version__

SCHEMA = "fitkit.model"
VERSION = 1
NORMALIZATION = "raw-lobes"

#: The wrappers around a lobe (they hold a ``"lobe"`` entry): type name -> (class, scalar fields).
_WRAPPERS = {"SchlickFresnel": (SchlickFresnel, ("f0",)), "Scaled": (Scaled, ("scale",))}
#: type name -> (class, scalar fields, array fields, static fields): every family's record, and the wrappers
_LOBES = {fam.cls.__name__: (fam.cls, *fam.file_params) for fam in FAMILIES.values()}
_LOBES.update({name: (cls, scalars, (), ()) for name, (cls, scalars) in _WRAPPERS.items()})
#: (type, static field) -> the value when a file leaves it out (files written before the field existed)
_OPTIONAL_STATIC = {(fam.cls.__name__, k): v for fam in FAMILIES.values() for k, v in fam.file_defaults.items()}

#: Limits checked before anything is built from a model file (untrusted input: each bounds the work of
#: loading, evaluating, integrating and exporting the model, which grows with these sizes).
MAX_FILE_BYTES = 1 << 20
MAX_LOBES = 16
MAX_NESTING = 3  # SchlickFresnel / Scaled wrappers around a lobe
MAX_COEFFICIENTS = 13  # a polynomial of degree 12, the largest a spec can fit
#: (lobe type, parameter) → (lowest, highest) accepted value
_RANGES = {(fam.cls.__name__, k): r for fam in FAMILIES.values() for k, r in fam.file_ranges.items()}
_RANGES.update({("SchlickFresnel", "f0"): (0.0, 1.0), ("Scaled", "scale"): (0.0, 1e6)})
#: (lobe type, static field) → (lowest, highest) of an integer field
_INTEGERS = {(fam.cls.__name__, k): r for fam in FAMILIES.values() for k, r in fam.file_integers.items()}


def _fail(where, field, expected, found):
    return ValueError(f"{where}: field '{field}': expected {expected}, found {found}")


def _lobe_to_dict(lobe) -> dict:
    name = type(lobe).__name__
    if name not in _LOBES:
        raise TypeError(f"model_to_dict: lobe type {name} has no model-file form; known: {sorted(_LOBES)}")
    _, scalars, arrays, static = _LOBES[name]
    params = {k: float(np.asarray(getattr(lobe, k))) for k in scalars}
    params.update({k: [float(v) for v in np.asarray(getattr(lobe, k)).reshape(-1)] for k in arrays})
    params.update({k: getattr(lobe, k) for k in static})
    out = {"type": name, "params": params}
    if name in _WRAPPERS:
        out["lobe"] = _lobe_to_dict(lobe.lobe)
    return out


def _finite(where, field, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(where, field, "a finite number", repr(value))
    return float(value)


def _lobe_from_dict(d, where, field, depth=0):
    if depth > MAX_NESTING:
        raise _fail(where, field, f"at most {MAX_NESTING} nested SchlickFresnel/Scaled wrappers", "more")
    if not isinstance(d, dict):
        raise _fail(where, field, "an object", type(d).__name__)
    name = d.get("type")
    if name not in _LOBES:
        raise _fail(where, f"{field}.type", f"one of {sorted(_LOBES)}", repr(name))
    cls, scalars, arrays, static = _LOBES[name]
    params = d.get("params")
    if not isinstance(params, dict):
        raise _fail(where, f"{field}.params", "an object", type(params).__name__)
    expected = set(scalars) | set(arrays) | set(static)
    params = dict(params)
    for (lobe_type, key), default in _OPTIONAL_STATIC.items():
        if lobe_type == name and key not in params:
            params[key] = default
    if set(params) != expected:
        raise _fail(where, f"{field}.params", f"keys {sorted(expected)}", f"{sorted(params)}")
    kw = {k: _finite(where, f"{field}.params.{k}", params[k]) for k in scalars}
    for k, value in kw.items():
        lo, hi = _RANGES.get((name, k), (-math.inf, math.inf))
        if not lo <= value <= hi:
            raise _fail(where, f"{field}.params.{k}", f"a number in [{lo:g}, {hi:g}]", repr(value))
    for k in arrays:
        v = params[k]
        if not isinstance(v, list) or not v or len(v) > MAX_COEFFICIENTS:
            raise _fail(where, f"{field}.params.{k}", f"a list of 1 … {MAX_COEFFICIENTS} numbers",
                        f"{len(v)} entries" if isinstance(v, list) else repr(v)[:60])
        kw[k] = np.array([_finite(where, f"{field}.params.{k}[{i}]", x) for i, x in enumerate(v)])
    for k in static:
        kw[k] = params[k]
        lo, hi = _INTEGERS.get((name, k), (None, None))
        if lo is not None and not (isinstance(kw[k], int) and not isinstance(kw[k], bool) and lo <= kw[k] <= hi):
            raise _fail(where, f"{field}.params.{k}", f"an integer in {lo} … {hi}", repr(kw[k]))
    args = []
    if name in _WRAPPERS:
        args.append(_lobe_from_dict(d.get("lobe"), where, f"{field}.lobe", depth + 1))
    try:
        return cls(*args, **kw)
    except (ValueError, TypeError) as e:
        raise _fail(where, field, f"valid {name} parameters", str(e)) from None


def spec_of_model(model: Model):
    """The ModelSpec a Model's lobes correspond to (ValueError when there is none)."""
    terms = []
    for k, lobe in enumerate(model.lobes):
        fresnel = isinstance(lobe, SchlickFresnel)
        base = lobe.lobe if fresnel else lobe
        fam = family_of_lobe(base)
        if fam is None:
            raise ValueError(f"Model.lobes[{k}] ({type(base).__name__}) has no model-spec name")
        masking = getattr(base, "masking", None)
        terms.append(fam.spec_term(base) + (f":{masking}" if masking else "") + (":fresnel" if fresnel else ""))
    return parse_spec("+".join(terms))


def _number(value) -> float | None:
    """A diagnostic as a JSON number; ``null`` where it is not finite (JSON has no infinity).

    An infinite condition number (a singular Jacobian, for example a lobe that holds no
    energy) or an infinite standard error is written as ``null``.
    """
    value = float(value)
    return value if np.isfinite(value) else None


def _json_numbers(value):
    """Diagnostics as JSON: non-finite numbers become ``null`` (JSON has no infinity), tuples lists."""
    if isinstance(value, dict):
        return {k: _json_numbers(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_numbers(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str) or value is None:
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    return _number(value)


def model_to_dict(model_or_result, *, diagnostics=None) -> dict:
    """The JSON-ready dict of a Model or FitResult (schema in the module docstring).

    A FitResult (or any object with a ``model_file_record()`` method returning ``model``, ``spec``,
    ``source``, ``source_hash`` and ``diagnostics``) is written with its fit diagnostics.
    """
    record = getattr(model_or_result, "model_file_record", None)
    if callable(record):
        r = record()
        model, spec, source, source_hash = r["model"], r["spec"], r["source"], r["source_hash"]
        diagnostics = _json_numbers({**r["diagnostics"], **(diagnostics or {})})
    elif isinstance(model_or_result, Model):
        model, source, source_hash = model_or_result, "<memory>", ""
        try:
            spec = str(spec_of_model(model))
        except ValueError:
            spec = None
    else:
        raise TypeError(f"model_to_dict(model_or_result=...) must be a Model or FitResult, "
                        f"got {type(model_or_result).__name__}")
    weights = np.asarray(model.weights, dtype=np.float64)
    return {
        "schema": SCHEMA, "version": VERSION, "fitkit_version": __version__, "spec": spec,
        "channels": list(model.channels), "normalization": NORMALIZATION,
        "lobes": [_lobe_to_dict(lobe) for lobe in model.lobes],
        "weights": [[float(v) for v in row] for row in weights],
        "diagnostics": diagnostics, "source": source, "source_hash": source_hash,
    }


def model_from_dict(d, *, where: str = "<dict>") -> Model:
    """Validate a model dict and build the Model (errors name ``where`` and the field)."""
    if not isinstance(d, dict):
        raise _fail(where, "<root>", "a JSON object", type(d).__name__)
    if d.get("schema") != SCHEMA:
        raise _fail(where, "schema", repr(SCHEMA), repr(d.get("schema")))
    if d.get("version") != VERSION:
        raise _fail(where, "version", f"{VERSION} (this fitkit reads version {VERSION})", repr(d.get("version")))
    if d.get("normalization") != NORMALIZATION:
        raise _fail(where, "normalization", repr(NORMALIZATION), repr(d.get("normalization")))
    lobes = d.get("lobes")
    if not isinstance(lobes, list) or not lobes or len(lobes) > MAX_LOBES:
        raise _fail(where, "lobes", f"a list of 1 … {MAX_LOBES} lobes",
                    f"{len(lobes)} entries" if isinstance(lobes, list) else repr(lobes)[:60])
    lobes = [_lobe_from_dict(x, where, f"lobes[{k}]") for k, x in enumerate(lobes)]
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
            if v < 0:  # a negative weight makes a negative BRDF: no fitkit model has one
                raise _fail(where, f"weights[{k}][{c}]", "a number ≥ 0", repr(v))
    spec = d.get("spec")
    if spec is not None:
        if not isinstance(spec, str):
            raise _fail(where, "spec", "a spec string or null", repr(spec))
        try:
            parse_spec(spec)
        except ValueError as e:
            raise _fail(where, "spec", "a valid model spec", str(e)) from None
    return Model(lobes, np.array(rows), channels=tuple(channels))


def save_model(model_or_result, path, *, unphysical: str | None = None) -> None:
    """Write a Model or FitResult as a versioned JSON model file (atomically).

    ``unphysical``: the reason a model exported with ``allow_unphysical`` is not physical, stored as the
    file's ``"unphysical"`` field (absent otherwise).
    """
    d = model_to_dict(model_or_result)
    if unphysical is not None:
        d["unphysical"] = str(unphysical)
    text = json.dumps(d, indent=1, allow_nan=False)
    write_text(path, text + "\n")


def load_model(path) -> Model:
    """Read and validate a model file written by :func:`save_model`."""
    path = pathlib.Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)  # bounded: a device or a huge file is not read whole
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read model file: {e}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ValueError(f"{path}: a model file is at most {MAX_FILE_BYTES} bytes; this one is larger")
    try:
        d = json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(f"non-finite {c}")))
    except ValueError as e:
        raise ValueError(f"{path}: not a valid JSON model file: {e}") from None
    except RecursionError:
        raise ValueError(f"{path}: not a valid model file: JSON nested too deeply") from None
    return model_from_dict(d, where=str(path))
