"""Output conventions shared by every subcommand: human text on stderr, ``--json`` on stdout."""

from __future__ import annotations

import json
import sys

import numpy as np


class FitFailed(Exception):
    """Raised by a subcommand when a fit did not converge or broke a constraint (exit code 2)."""


class Output:
    def __init__(self, *, json_mode: bool, quiet: bool, verbose: bool):
        self.json_mode = json_mode
        self.quiet = quiet
        self.verbose = verbose

    def info(self, text: str) -> None:
        """Human-readable text (stderr), silenced by --quiet."""
        if not self.quiet:
            print(text, file=sys.stderr)

    def debug(self, text: str) -> None:
        if self.verbose:
            print(text, file=sys.stderr)

    def progress(self, label: str, unit: str = "step"):
        """A ``progress(done, total)`` callback drawing a bar on stderr (rate and ETA in ``unit``s; silent with
        --quiet or --json)."""
        if self.quiet or self.json_mode:
            return None
        from tqdm import tqdm

        state = {}

        def update(done, total):
            bar = state.get("bar")
            if bar is None:
                bar = state["bar"] = tqdm(total=total, desc=label, file=sys.stderr, leave=False, unit=unit)
            bar.update(done - bar.n)
            if done >= total:
                bar.close()
                state.pop("bar")

        return update

    def result(self, obj) -> None:
        """The machine-readable result: printed as JSON on stdout with --json."""
        if self.json_mode:
            json.dump(to_jsonable(obj), sys.stdout, indent=2, sort_keys=True)
            sys.stdout.write("\n")


def to_jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "__array__"):
        arr = np.asarray(obj)
        return arr.tolist() if arr.ndim else arr.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def table(rows: list[list], header: list[str]) -> str:
    cells = [header] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[k]) for r in cells) for k in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
