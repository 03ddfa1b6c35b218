"""The frame of every generated function: symbol names valid in C, GLSL and HLSL at once, the three
dialects (type and function names, literals, arrays), the statement collector the per-lobe emitters write
into (``Emitter``, with the shared intermediate values of the halfway vector), and the model as the
exporters take it (a lobe wrapped as a model; RGB weights). The lobes' code is in ``_codegen``."""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from .._lobes import AbstractLobe
from .._model import Model
from .._version import __version__

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# Words reserved in C99, GLSL or HLSL that a user might plausibly pick as a name.
_RESERVED = frozenset(
    {"auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
     "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return",
     "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void",
     "volatile", "while", "vec3", "float3", "main", "in", "out", "inout", "uniform", "half", "bool"}
)


def name_from_path(path) -> str:
    """The default symbol prefix of an exported file: its stem made an identifier (``garnet-red.h`` →
    ``garnet_red``; a leading digit, a reserved word or an empty stem gets a ``brdf_`` prefix)."""
    import pathlib

    stem = re.sub(r"[^A-Za-z0-9_]", "_", pathlib.Path(path).stem)
    stem = re.sub(r"_{2,}", "_", stem).strip("_")[:MAX_NAME - 5].rstrip("_")  # room for a "brdf_" prefix
    if not stem or not _IDENT.match(stem) or stem in _RESERVED or stem.startswith("gl_"):
        stem = f"brdf_{stem}".rstrip("_")
    return stem


#: Longest symbol name: C99 guarantees 63 significant initial characters of an internal identifier
#: (§5.2.4.1); the exported symbols append a suffix (``_eval``, ``_weights``) to the name.
MAX_NAME = 48


def check_name(name, owner: str = "export") -> str:
    """Validate ``name`` as an identifier valid in C99, GLSL and HLSL; returns it.

    The one rule for every generated symbol prefix (model exports and approximation tables); errors name
    ``owner(name=...)``.
    """
    if not isinstance(name, str) or not _IDENT.match(name):
        shown = name if not isinstance(name, str) or len(name) <= 60 else f"{name[:40]}…' ({len(name)} characters)"
        raise ValueError(f"{owner}(name={shown!r}) must be a C identifier ([A-Za-z_][A-Za-z0-9_]*)")
    if len(name) > MAX_NAME:
        raise ValueError(f"{owner}(name='{name[:40]}…') is {len(name)} characters; at most {MAX_NAME} (C99 keeps 63 "
                         "significant characters, and the exported symbols add a suffix)")
    if name in _RESERVED or name.startswith("gl_") or "__" in name:
        raise ValueError(
            f"{owner}(name={name!r}) is reserved in C, GLSL or HLSL (keywords, 'gl_' prefix, '__')"
        )
    return name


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
    "cico": ("iz * oz", ("iz", "oz")),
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
        return dict(comps, sqrt=d.fn("sqrt"), max=d.fn("max"), one=d.lit(1.0), tiny=d.lit(1e-30))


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


