"""The text of a model spec (``lambert+ggx:fresnel``) and of a lobe string (``blinn(100)``) checked before
it is parsed: its length, its characters and a spec's number of terms.

The grammars themselves (family names, degrees, modifiers, arguments) are ``fitkit._spec.parse_spec`` and
``fitkit._lobe_string.lobe_from_string``, which check this first; the command line checks it before loading
JAX.
"""

from __future__ import annotations

#: At most this many terms in a spec (``lambert+ggx:fresnel+ggx`` has 3).
MAX_TERMS = 8
#: Longest spec text (64 characters a term)
MAX_SPEC_CHARS = 64 * MAX_TERMS


def check_spec_text(spec, owner: str = "parse_spec") -> str:
    """``spec`` when it is a string of at most :data:`MAX_SPEC_CHARS` ASCII characters and at most
    :data:`MAX_TERMS` terms; else ValueError naming ``owner(spec=...)``."""
    if not isinstance(spec, str):
        raise TypeError(f"{owner}(spec=...) must be a string, got {type(spec).__name__}")
    if len(spec) > MAX_SPEC_CHARS:
        raise ValueError(f"{owner}(spec=...): {len(spec)} characters; a spec has at most {MAX_TERMS} terms")
    if not spec.isascii():
        raise ValueError(f"{owner}(spec={spec!r}): only ASCII letters, digits, ':' and '+' are allowed")
    terms = spec.count("+") + 1
    if terms > MAX_TERMS:
        raise ValueError(f"{owner}(spec=...): {terms} terms; a spec has at most {MAX_TERMS}")
    return spec


#: Longest lobe string (``ggx(0.3, vcavity):fresnel(0.04)`` is 31 characters; a poly(…) lists 13 numbers)
MAX_LOBE_CHARS = 512


def check_lobe_text(text) -> str:
    """``text`` when it is a non-empty ASCII string of at most :data:`MAX_LOBE_CHARS` characters."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError("lobe string must be a non-empty string such as 'blinn(100)'")
    if len(text) > MAX_LOBE_CHARS:
        raise ValueError(f"lobe string '{text[:40]}…' is {len(text)} characters; at most {MAX_LOBE_CHARS}")
    if not text.isascii():
        raise ValueError(f"lobe string {text!r}: expected NAME or NAME(args) in ASCII, e.g. 'blinn(100)'")
    return text
