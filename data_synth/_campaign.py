"""A synthetic campaign: truth × geometry × noise → fitkit.Samples, and writing it."""

from __future__ import annotations

import inspect
import pathlib

import numpy as np

import fitkit
import fitkit.io

from ._geometry import GEOMETRIES, _unit, geometry as _geometry, parse_geometry
from ._noise import Campaign, apply_noise, format_noise, parse_noise
from ._presets import PRESETS, preset, spectral_preset
from ._spectral import wavelengths_of

__all__ = ["resolve_material", "synthesize", "write_campaign"]


def resolve_material(material, *, spectral: bool = False):
    """``(model, label)`` of a preset name or a fitkit Model or lobe."""
    if isinstance(material, str):
        if material in PRESETS:
            return (spectral_preset(material) if spectral else preset(material)), material
        # A model spec ("lambert+blinn") names shapes without values, so it cannot be a truth.
        raise ValueError(f"synthesize(material={material!r}) must be one of the presets "
                         f"{sorted(PRESETS)}, a fitkit Model or lobe, or a model file loaded with fitkit.load_model")
    elif isinstance(material, fitkit.Model):
        model, label = material, "model"
    elif isinstance(material, fitkit.AbstractLobe):
        model, label = fitkit.Model([material], np.ones((1, 1))), type(material).__name__
    else:
        raise TypeError(f"synthesize(material=...) must be a preset name, a fitkit Model or lobe; "
                        f"got {type(material).__name__}")
    if spectral:
        try:
            wavelengths_of(model)
        except ValueError:
            raise ValueError(f"synthesize(material={label!r}, spectral=True): the model's channels "
                             f"{model.channels} are not wavelengths; use a preset name or a Model "
                             "with channels like '400nm'") from None
    return model, label


def _directions(geometry, seed):
    """(wi, wo, label): a geometry name/string (random ones get ``seed``) or a (wi, wo) pair."""
    if isinstance(geometry, str):
        name, params = parse_geometry(geometry)
        base = params.get("base", "hemisphere") if name == "instrument" else name
        gen = GEOMETRIES.get(base)
        if gen is not None and "seed" in inspect.signature(gen).parameters and "seed" not in params:
            params["seed"] = seed
        wi, wo = _geometry(name, **params)
        label = name + (":" + ",".join(f"{k}={v}" for k, v in params.items()) if params else "")
        return wi, wo, label
    try:
        wi, wo = geometry
    except (TypeError, ValueError):
        raise TypeError("synthesize(geometry=...) must be a geometry name/string or a (wi, wo) pair "
                        f"of (N, 3) arrays; got {type(geometry).__name__}") from None
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    if wi.ndim != 2 or wi.shape[1] != 3 or wi.shape != wo.shape:
        raise ValueError(f"synthesize(geometry=(wi, wo)): expected two (N, 3) arrays, got {wi.shape}, {wo.shape}")
    return wi, wo, f"explicit:{wi.shape[0]} pairs"


def synthesize(material, geometry, *, noise=None, seed: int = 0, spectral: bool = False) -> fitkit.Samples:
    """A synthetic gonioreflectometer campaign with known truth.

    Parameters
    ----------
    material : str, fitkit.Model or fitkit lobe
        A preset name (:data:`data_synth.PRESETS`), a Model (any channels), a lobe (one
        channel), or a model spec string when ``fitkit.parse_spec`` exists.
    geometry : str or (wi, wo)
        A geometry name or string form ``"name:key=val,..."`` (see
        :func:`data_synth.geometry`); random geometries without their own ``seed``
        use ``seed``. Or explicit direction arrays.
    noise : str or sequence of NoiseTerm, optional
        Noise string form (:func:`data_synth.parse_noise`), applied in order; none by default.
    seed : int
        Campaign seed: the geometry's (when random) and every noise term's Generator
        derive from it. Same inputs and seed → identical samples (and files).
    spectral : bool
        Use the spectral version of a preset (31 bands, 400–700 nm): channels
        ``"400nm"``, …; :func:`data_synth.to_rgb` converts the campaign to RGB.

    Returns
    -------
    fitkit.Samples
        Values in 1/sr at the *reported* directions (equal to the true ones unless
        ``jitter`` is in the noise). Negative values from noise are kept
        (``negative="keep"``): readers and fitters apply their own policy. Without
        noise, ``values == truth(samples.wi, samples.wo)`` exactly. Provenance notes
        record truth, geometry, noise and seed.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"synthesize(seed={seed!r}) must be a non-negative integer")
    model, label = resolve_material(material, spectral=spectral)
    terms = parse_noise(noise)
    wi, wo, glabel = _directions(geometry, int(seed))
    # Validate and normalise the directions exactly as Samples does, then evaluate there.
    probe = fitkit.Samples(wi, wo, np.zeros((wi.shape[0], 1)), source="synthesize(geometry)")
    # Fixed points of the normalisation: Samples(...) below leaves them bit-identical.
    wi_n, wo_n = _unit(np.asarray(probe.wi, np.float64)), _unit(np.asarray(probe.wo, np.float64))
    values = np.asarray(model(wi_n, wo_n), dtype=np.float64)
    c = Campaign(wi_n, wo_n, wi_n, wo_n, values, np.ones(wi_n.shape[0], dtype=bool))
    c = apply_noise(c, terms, int(seed))
    if not c.keep.any():
        raise ValueError(f"synthesize: the noise {format_noise(terms)!r} dropped every sample")
    notes = (f"synthetic truth: {label}", f"geometry: {glabel}",
             f"noise: {format_noise(terms) or 'none'}", f"seed: {int(seed)}")
    if spectral:
        notes += ("spectral: 400-700 nm step 10",)
    k = c.keep
    return fitkit.Samples(c.wi_reported[k], c.wo_reported[k], c.values[k], channels=model.channels,
                          negative="keep", source=f"synthetic:{label}", notes=notes,
                          dtype=probe.values.dtype)


def write_campaign(samples: fitkit.Samples, path, **kwargs) -> pathlib.Path:
    """Write a campaign with fitkit's writers (format from the extension: CSV, Cornell, MERL).

    Calls ``fitkit.io.write(path, samples, **kwargs)``: ``.csv``/``.tsv``, ``.brdf``
    (Cornell spectral text; channels ``"400nm"``…), ``.binary`` (MERL; 3 channels, one
    sample per cell, e.g. the ``merl`` geometry). Writes are atomic.
    """
    if not isinstance(samples, fitkit.Samples):
        raise TypeError(f"write_campaign(samples=...) must be a fitkit.Samples, got {type(samples).__name__}")
    path = pathlib.Path(path)
    return pathlib.Path(fitkit.io.write(path, samples, **kwargs) or path)
