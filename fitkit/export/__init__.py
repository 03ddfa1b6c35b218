"""Export fitkit models to engines: C99, GLSL and HLSL source, EXR coefficient tables.

Public surface:

* :func:`export` (source text) and :func:`write` (atomic file write, format from the
  extension) — formats selected by name from :data:`FORMATS`: C, GLSL, HLSL, and a Mitsuba 3 BSDF plugin
  (a Python module, ``.py``);
* :func:`write_exr_table` / :func:`read_exr_table` — named-channel EXR lookup tables;
* :func:`write_model_exr` / :func:`read_model_exr` — a model's coefficients as an EXR table;
* :func:`instruction_count` — instructions per evaluation of the exported C (callgrind);
* :func:`export_params` — a spec's BRDF as a function of its parameter vector (C, GLSL, HLSL), for engines
  that drive it from the parameter maps of ``fitkit.fit_capture``.

Conventions (docs/export.md): wi, wo unit vectors in the local frame, z = normal, both
pointing away from the surface; the result is the BRDF in 1/sr per RGB channel, no
cosine factor, zero at or below the horizon.
"""

from __future__ import annotations

import pathlib
import warnings

from .._atomic import write_text
from .._door.names import check_name, name_from_path
from .._door.paths import EXTENSIONS as EXTENSIONS  # file extension → format name, for write()
from .._door.paths import export_format
from .._energy_report import physical_violation
from .._model_file import save_model
from .._validate import validate_method
from ._c import export_c as export_c
from ._cost import instruction_count as instruction_count
from ._dialect import as_model
from ._exr import read_exr_table as read_exr_table
from ._exr import read_model_exr as read_model_exr
from ._exr import write_exr_table as write_exr_table
from ._exr import write_model_exr as write_model_exr
from ._glsl import export_glsl as export_glsl
from ._hlsl import export_hlsl as export_hlsl
from ._mitsuba import export_mitsuba as export_mitsuba
from ._params_code import PARAM_FORMATS

#: Source formats: name → exporter(model, name) -> str.
FORMATS = {"c": export_c, "glsl": export_glsl, "hlsl": export_hlsl, "mitsuba": export_mitsuba}


def export(model, format: str, *, name: str = "fitkit_brdf") -> str:
    """Source text of ``model`` (a :class:`fitkit.Model` or a single lobe) in ``format``.

    Parameters
    ----------
    model : fitkit.Model or fitkit.AbstractLobe
        A lobe is exported as a one-channel model of weight 1. Models must have 3
        channels (RGB) or 1 (replicated to RGB).
    format : {"c", "glsl", "hlsl", "mitsuba"}
    name : str
        Prefix of every generated symbol (``NAME_eval``, ``NAME_weights``, ...), and the
        plugin's name for ``"mitsuba"``; must be a C identifier.

    Returns
    -------
    str
        C99 header / GLSL snippet / HLSL snippet / Python module registering a Mitsuba 3
        BSDF plugin (``register()``; :func:`export_mitsuba`).

    Examples
    --------
    >>> import fitkit, fitkit.export
    >>> src = fitkit.export.export(fitkit.Lambert(), "c", name="white")
    >>> "static inline void white_eval(const float wi[3], const float wo[3], float out[3])" in src
    True
    """
    check_name(name)
    validate_method(format, FORMATS, "export", "format")
    return FORMATS[format](model, name=name)


def write(model, path, format: str | None = None, *, name: str | None = None,
          allow_unphysical: bool = False, shown_path=None, on_measure=None) -> pathlib.Path:
    """Write ``model`` to ``path`` atomically; ``format`` defaults from the extension.

    ``name``, the prefix of every generated symbol (``NAME_eval``, its constants, the ``NAME_H`` guard),
    defaults to the file's stem made an identifier (``garnet.h`` → ``garnet_eval``), so two exported
    headers included in one file do not collide.

    Extensions: ``.h`` → C, ``.glsl`` → GLSL, ``.hlsl`` → HLSL, ``.py`` → Mitsuba 3 plugin, ``.exr`` → the model's
    coefficient table (:func:`write_model_exr`), ``.json`` → the versioned model file. Nothing is written when generation
    fails, and an existing file is left untouched.

    Physics at the door: a model that is not physical (``fitkit._energy_report.physical_violation``: a
    non-finite parameter, a negative weight or lobe, max albedo above 1 in a channel) is refused with a
    ``ValueError`` naming the file and the reason. ``allow_unphysical=True`` writes it anyway with one
    warning, and marks the output: a ``NOT PHYSICAL`` comment first in C/GLSL/HLSL, an ``"unphysical"``
    field in the model file, a ``fitkit.unphysical`` attribute in the EXR table. ``shown_path``: the path
    messages name (default ``path``; a staged write names its final target). ``on_measure()``: called before the
    check measures the dense max albedo (no closed form or bound decides it and no earlier measurement of this
    model is remembered: seconds to tens of seconds), for example to say what the wait is for.
    """
    path = pathlib.Path(path)
    name = name_from_path(path) if name is None else name
    check_name(name)
    format = export_format(path, format)
    shown = path if shown_path is None else shown_path
    reason = physical_violation(as_model(model), on_measure=on_measure)
    if reason is not None:
        if not allow_unphysical:
            raise ValueError(f"{shown}: refusing to export a model that is not physical: {reason} "
                             "(allow_unphysical=True, or --allow-unphysical, exports it marked as such)")
        warnings.warn(f"{shown}: exporting a model that is not physical: {reason}", UserWarning, stacklevel=2)
    if format == "exr":
        return write_model_exr(model, path, unphysical=reason)
    if format == "json":  # the versioned fitkit model file (fitkit.save_model)

        save_model(as_model(model), path, unphysical=reason)
        return path
    text = FORMATS[format](model, name=name)  # generate fully before touching the file
    if reason is not None:
        mark = f"fitkit: NOT PHYSICAL, exported with allow_unphysical: {reason}"
        text = (f"# {mark}\n" if format == "mitsuba" else f"/* {mark} */\n") + text
    return write_text(path, text)


def export_params(spec, format: str, name: str = "fitkit_maps") -> str:
    """Source of ``NAME_eval_params(wi, wo, params)``: the BRDF of ``spec`` with its natural parameters (in the
    order of ``BatchFitResult.natural_names``, the channels of ``fit_capture``'s ``params.exr``) as an argument.

    ``format``: ``"c"``, ``"glsl"`` or ``"hlsl"``. Specs of ``lambert`` and ``ggx`` terms (any masking, with or
    without ``:fresnel``); another spec is a ``ValueError`` naming the term. docs/export.md.
    """
    validate_method(format, PARAM_FORMATS, "export_params", "format")
    return PARAM_FORMATS[format](spec, name=check_name(name))

