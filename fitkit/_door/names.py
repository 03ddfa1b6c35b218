"""Symbol prefixes of generated code: identifiers valid in C99, GLSL and HLSL at once, at most
:data:`MAX_NAME` characters, none reserved; and the default prefix of an exported file, from its name."""

from __future__ import annotations

import pathlib
import re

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
