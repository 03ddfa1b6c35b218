"""The frame of every generated function: the three
dialects (type and function names, literals, arrays), the statement collector the per-lobe emitters write
into (``Emitter``, with the shared intermediate values of the halfway vector), and the model as the
exporters take it (a lobe wrapped as a model; RGB weights). The lobes' code is in ``_codegen``."""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from .._lobes import AbstractLobe
from .._lobes._microfacet import COS_FLOOR
from .._model import Model
from .._version import __version__


@dataclasses.dataclass(frozen=True)
class Dialect:
    """How one shading language spells the pieces the emitters use."""

    language: str
    functions: dict  # generic name → language name
    literal_suffix: str
    array: str  # format with name, n, values
    read_component: str  # format with vec, index, axis

    def fn(self, name: str) -> str:
        return self.functions[name]

    def lit(self, x: float) -> str:
        f = np.float32(x)
        if not np.isfinite(f):
            raise ValueError(f"constant {x!r} is not representable in float32")
        text = str(f)  # shortest decimal that round-trips the float32
        if "." not in text and "e" not in text:
            text += ".0"
        return text + self.literal_suffix


def declare_used(components: dict, lines, always=()) -> list[str]:
    """``float NAME = EXPR;`` for each component the lines read (or in ``always``), in the given order: a value
    nothing reads is left out (an unused variable fails ``gcc -Wall -Werror``)."""
    text = "\n".join(lines)
    return [f"float {n} = {v};" for n, v in components.items() if n in always or re.search(rf"\b{n}\b", text)]


def version_text() -> str:
    """The installed fitkit version, for generated comments."""
    return __version__


def f64(x) -> np.ndarray:
    """A concrete lobe parameter as float64 (export happens outside jit)."""
    try:
        return np.asarray(x, dtype=np.float64)
    except Exception as err:  # a tracer
        raise TypeError("export needs concrete lobe parameters, not traced values (call it outside jit)") from err


# Shared intermediate values: name → (expression template, dependencies).
# Templates use {pow}, {sqrt}, {min}, {max} and {lit:...} placeholders filled per dialect.
_SHARED = {
    "ix": ("{wi0}", ()), "iy": ("{wi1}", ()), "iz": ("{wi2}", ()),
    "ox": ("{wo0}", ()), "oy": ("{wo1}", ()), "oz": ("{wo2}", ()),
    "sx": ("ix + ox", ("ix", "ox")), "sy": ("iy + oy", ("iy", "oy")), "sz": ("iz + oz", ("iz", "oz")),
    "sxy2": ("sx * sx + sy * sy", ("sx", "sy")),
    "len2": ("sxy2 + sz * sz", ("sxy2", "sz")),
    "len": ("{sqrt}(len2)", ("len2",)),
    "w": ("sxy2 / (len * (len + sz))", ("sxy2", "len", "sz")),  # 1 − N·H without cancellation
    "u": ("{one} - w", ("w",)),  # N·H
    "vhi": ("(ix * sx + iy * sy + iz * sz) / len", ("ix", "iy", "iz", "sx", "sy", "sz", "len")),
    "vho": ("{max}((ox * sx + oy * sy + oz * sz) / len, {tiny})", ("ox", "oy", "oz", "sx", "sy", "sz", "len")),
    "rv": ("-ix * ox - iy * oy + iz * oz", ("ix", "ox", "iy", "oy", "iz", "oz")),  # reflect(wi)·wo
    "ci2": ("iz * iz", ("iz",)), "co2": ("oz * oz", ("oz",)),
    # the microfacet denominator's cosines, each at least fitkit._lobes._microfacet.COS_FLOOR (as the library's)
    "cico": ("{max}(iz, {cos_floor}) * {max}(oz, {cos_floor})", ("iz", "oz")),
}


class Emitter:
    """Collects the constants and statements of one generated function."""

    def __init__(self, dialect: Dialect, name: str):
        self.d = dialect
        self.name = name
        self.consts: list[str] = []
        self.lines: list[str] = []
        self.needed: set[str] = {"iz", "oz"}
        self._count = 0

    def uid(self) -> int:
        self._count += 1
        return self._count - 1

    def need(self, *names):
        for n in names:
            if n not in self.needed:
                self.needed.add(n)
                self.need(*_SHARED[n][1])

    def const_array(self, label: str, values, comment: str) -> str:
        values = np.atleast_1d(np.asarray(values, dtype=np.float64))
        arr = f"{self.name}_{label}"
        body = ", ".join(self.d.lit(v) for v in values)
        self.consts.append(f"/* {comment} */")
        self.consts.append(self.d.array.format(name=arr, n=values.size, values=body))
        return arr

    def local(self, expr: str) -> str:
        var = f"t{self.uid()}"
        self.lines.append(f"float {var} = {expr};")
        return var

    def shared_prologue(self, outs=()) -> list[str]:
        """The shared values the statements use, in dependency order. The cosines iz and oz are always
        available to the lobes; a value nothing reads is left out (an unused variable fails
        ``gcc -Wall -Werror``: a Lambert-only model reads neither)."""
        fmt = self._fmt()
        text = "\n".join([*self.lines, *outs, *(_SHARED[n][0] for n in self.needed)])
        used = {n for n in self.needed if n not in ("iz", "oz") or re.search(rf"\b{n}\b", text)}
        return [f"float {n} = {_SHARED[n][0].format(**fmt)};" for n in _SHARED if n in used]

    def _fmt(self):
        d = self.d
        comps = {f"wi{k}": d.read_component.format(vec="wi", index=k, axis="xyz"[k]) for k in range(3)}
        comps.update({f"wo{k}": d.read_component.format(vec="wo", index=k, axis="xyz"[k]) for k in range(3)})
        return dict(comps, sqrt=d.fn("sqrt"), max=d.fn("max"), one=d.lit(1.0), tiny=d.lit(1e-30),
                    cos_floor=d.lit(COS_FLOOR))


def as_model(model) -> Model:
    """A Model, or a bare lobe wrapped as a one-channel model of weight 1."""
    if isinstance(model, AbstractLobe):
        return Model([model], [1.0])
    if not isinstance(model, Model):
        raise TypeError(f"export(model=...) must be a fitkit.Model or a lobe, got {type(model).__name__}")
    return model


def rgb_weights(model: Model) -> np.ndarray:
    """(L, 3) float64 weights: a 1-channel model is replicated; C ∉ {1, 3} is an error."""
    w = f64(model.weights)
    if w.shape[1] == 1:
        return np.repeat(w, 3, axis=1)
    if w.shape[1] != 3:
        raise ValueError(
            f"export: the model has {w.shape[1]} channels {model.channels}; engines take RGB, so it "
            "must have 3 channels (or 1, replicated). Convert spectra to RGB before exporting."
        )
    return w


