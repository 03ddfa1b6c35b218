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
no eval. The checks that need no lobe built (size, nesting, fields, ranges, weights) are
``fitkit._door.model_file``'s, which the command line runs before loading JAX. Writes go
through ``fitkit._atomic``.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from ._atomic import write_text
from ._door.model_file import (
    FILE_FORMS,
    NORMALIZATION,
    SCHEMA,
    VERSION,
    check_model_dict,
    read_model_document,
)
from ._families import FAMILIES, family_of_lobe
from ._lobes import Scaled, SchlickFresnel
from ._model import Model
from ._spec import parse_spec
from ._version import __version__

#: lobe type (the class name) → the class: every family's, and the wrappers around a lobe
_CLASSES = {fam.cls.__name__: fam.cls for fam in FAMILIES.values()}
_CLASSES.update({"SchlickFresnel": SchlickFresnel, "Scaled": Scaled})


def _lobe_to_dict(lobe) -> dict:
    name = type(lobe).__name__
    if _CLASSES.get(name) is not type(lobe):
        raise TypeError(f"model_to_dict: lobe type {name} has no model-file form; known: {sorted(_CLASSES)}")
    form = FILE_FORMS[name]
    params = {k: float(np.asarray(getattr(lobe, k))) for k in form.scalars}
    params.update({k: [float(v) for v in np.asarray(getattr(lobe, k)).reshape(-1)] for k in form.arrays})
    params.update({k: getattr(lobe, k) for k in form.static})
    out = {"type": name, "params": params}
    if form.wraps:
        out["lobe"] = _lobe_to_dict(lobe.lobe)
    return out


def _build_lobe(d, where, field):
    """The lobe of a checked lobe document (``fitkit._door.model_file.check_model_dict``)."""
    name, form = d["type"], FILE_FORMS[d["type"]]
    kw = dict(d["params"])
    for k in form.arrays:
        kw[k] = np.array(kw[k])
    args = [_build_lobe(d["lobe"], where, f"{field}.lobe")] if form.wraps else []
    try:
        return _CLASSES[name](*args, **kw)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}: field '{field}': expected valid {name} parameters, found {e}") from None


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
    d = check_model_dict(d, where=where)
    lobes = [_build_lobe(x, where, f"lobes[{k}]") for k, x in enumerate(d["lobes"])]
    if d["spec"] is not None:
        try:
            parse_spec(d["spec"])
        except ValueError as e:
            raise ValueError(f"{where}: field 'spec': expected a valid model spec, found {e}") from None
    return Model(lobes, np.array(d["weights"]), channels=tuple(d["channels"]))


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
    return model_from_dict(read_model_document(path), where=str(pathlib.Path(path)))
