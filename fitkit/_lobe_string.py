"""Concrete lobes from short strings: ``"blinn(100)"``, ``"poly([0, 0.5, 1], 0.9)"``, ``"ggx(0.3):fresnel(0.04)"``.

Used by the command line (``fitkit albedo "blinn(100)"``). The grammar is strict and parsed without
``eval``: a name, optional arguments in parentheses (numbers or JSON lists of numbers, positional or
``key=value``), optionally ``:fresnel`` or ``:fresnel(f0)``. Model *specs* without values (``lambert+poly4``)
are a different thing: see ``fitkit.parse_spec``.
"""

from __future__ import annotations

import json
import re

from ._door.spec_text import check_lobe_text
from ._families import FAMILIES
from ._lobes import SchlickFresnel

#: lobe name (a spec family's name) → the lobe class it constructs (each family's record)
LOBE_CONSTRUCTORS = {name: fam.cls for name, fam in FAMILIES.items()}
_TERM = re.compile(r"^\s*([a-z]+)\s*(?:\((.*)\))?\s*$", re.S)


def _split_top_level(text: str) -> list[str]:
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    if "".join(cur).strip():
        parts.append("".join(cur))
    return parts


def _value(text: str, where: str):
    try:
        v = json.loads(text)
    except json.JSONDecodeError:
        v = None
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) or (
        isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v))
    if not ok:
        raise ValueError(f"{where}: expected a number or a list of numbers, got {text.strip()!r}")
    return v


def _args(text: str | None, where: str):
    pos, kw = [], {}
    if text is None or not text.strip():
        return pos, kw
    for part in _split_top_level(text):
        if "=" in part:
            key, val = part.split("=", 1)
            key = key.strip()
            if not key.isidentifier():
                raise ValueError(f"{where}: bad argument name {key!r}")
            kw[key] = _value(val, f"{where}, argument {key!r}")
        else:
            if kw:
                raise ValueError(f"{where}: positional argument after a keyword argument")
            pos.append(_value(part, where))
    return pos, kw


def lobe_from_string(text: str):
    """A concrete lobe from its short string form (module docstring).

    Examples
    --------
    >>> lobe_from_string("blinn(100)")
    BlinnPhong(n=f64[])
    """
    check_lobe_text(text)
    body, fresnel = text, None
    m = re.search(r":\s*fresnel\s*(?:\(([^()]*)\))?\s*$", text)
    if m:
        body, fresnel = text[: m.start()], (m.group(1) if m.group(1) is not None else "")
    t = _TERM.match(body)
    if not t:
        raise ValueError(f"lobe string {text!r}: expected NAME or NAME(args), e.g. 'blinn(100)'")
    name, arg_text = t.group(1), t.group(2)
    if name not in LOBE_CONSTRUCTORS:
        raise ValueError(f"lobe string {text!r}: unknown lobe {name!r}; must be one of {sorted(LOBE_CONSTRUCTORS)}")
    pos, kw = _args(arg_text, f"lobe string {text!r}")
    try:
        lobe = LOBE_CONSTRUCTORS[name](*pos, **kw)
    except TypeError as err:
        raise ValueError(f"lobe string {text!r}: {err}") from None
    if fresnel is not None:
        fpos, fkw = _args(fresnel, f"lobe string {text!r}, fresnel")
        lobe = SchlickFresnel(lobe, *fpos, **fkw)
    return lobe
