"""One check for every method family: a name looked up in its mapping (the style of colour-science's
``colour.utilities.validate_method``).

A method family in fitkit is a mapping from names to implementations plus one dispatcher that looks the
name up (losses, robust weights, solvers, metrics, export formats, tone maps, …). Every dispatcher
checks its argument with :func:`validate_method`, so the message has one form wherever the call came
from: ``fit_batch(loss='l3') must be one of: l2, cosine, cbrt, log, relative``. The command line takes
its choices from the same mappings (:func:`choices`).
"""

from __future__ import annotations

from collections.abc import Iterable


def choices(methods: Iterable) -> str:
    """The names of a method family for messages and help texts: ``"l2, cosine, cbrt"`` (None as ``none``)."""
    return ", ".join("none" if m is None else str(m) for m in methods)


def validate_method(value, methods, owner: str, argument: str):
    """``value`` when it names one of ``methods`` (a mapping's keys or a sequence); else a ValueError
    ``"<owner>(<argument>=<value>) must be one of: <names>"``. Unhashable values are rejected the same way."""
    try:
        known = value in methods
    except TypeError:  # a list or dict where a name was expected
        known = False
    if not known or isinstance(value, bool):
        raise ValueError(f"{owner}({argument}={value!r}) must be one of: {choices(methods)}")
    return value
