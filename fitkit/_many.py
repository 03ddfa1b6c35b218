"""A material library fitted file by file: one model per file and a results table, failures isolated, resumable.

``fit_many(files, spec, outdir)`` fits each file with :func:`fitkit.fit_file` (any format ``fitkit.io.read``
knows) and keeps, in ``outdir``:

- ``<stem>.json``: the model of each file that could be fitted (``<stem>-2.json`` … where two files share a
  stem);
- ``results.jsonl``: one JSON object per file (``RESULT_FIELDS``; ``warning`` is the fit's quality warning,
  as ``fitkit fit`` prints it, when a converged fit still explains little), rewritten atomically after every
  file, so an interrupted run leaves a table of what was done;
- ``results.csv``: the same table for a spreadsheet (the max albedo as the largest over channels).

A file that cannot be read or fitted (a missing or corrupted file, too few samples) fails alone: its row holds
``result = "error"`` and the one-line message, and the others go on. Run again with the same arguments and the
files already fitted with the same spec and options (their model file still there) are skipped; failed files
are tried again. ``redo=True`` fits everything again.
"""

from __future__ import annotations

import csv
import io
import json
import math
import pathlib
import time

from ._atomic import write_text
from ._door.paths import check_output_file
from ._fit._options import fit_options
from ._pipeline import fit_file
from ._spec import parse_spec

#: the columns of the results table
RESULT_FIELDS = ("file", "spec", "loss", "energy", "rgb", "result", "converged", "rel_rmse", "max_albedo",
                 "n_samples", "time_s", "model", "message", "warning")
TABLE_JSONL = "results.jsonl"
TABLE_CSV = "results.csv"


def _model_names(files) -> list[str]:
    """``<stem>.json`` per file, ``<stem>-k.json`` for the k-th file of a repeated stem (in the given order)."""
    seen: dict[str, int] = {}
    names = []
    for f in files:
        stem = pathlib.Path(f).stem or "model"
        seen[stem] = seen.get(stem, 0) + 1
        names.append(f"{stem}.json" if seen[stem] == 1 else f"{stem}-{seen[stem]}.json")
    return names


def read_results(outdir) -> list[dict]:
    """The rows of ``outdir/results.jsonl`` (none when it is absent; a line that is not a JSON object is
    skipped: the table is rewritten whole after every file, so only an edit makes one)."""
    path = pathlib.Path(outdir) / TABLE_JSONL
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and isinstance(row.get("file"), str):
            rows.append(row)
    return rows


def _write_tables(outdir: pathlib.Path, rows: list[dict]) -> None:
    write_text(outdir / TABLE_JSONL, "".join(json.dumps(r, allow_nan=False) + "\n" for r in rows))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        alb = r.get("max_albedo")
        w.writerow({**r, "max_albedo": max(alb) if isinstance(alb, list) and alb else alb})
    write_text(outdir / TABLE_CSV, buf.getvalue())


def _key(row) -> tuple:
    return row.get("file"), row.get("spec"), row.get("loss"), row.get("energy"), bool(row.get("rgb"))


def _finite(x):
    """A number for the table; None where it is not finite (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def fit_many(files, spec: str, outdir, *, rgb: bool = False, redo: bool = False, on_file=None,
             **options) -> list[dict]:
    """Fit ``spec`` to every file of ``files`` into ``outdir`` (module docstring); returns the table's rows in
    the order of ``files``.

    ``options``: the fit's options, as for :func:`fitkit.fit` (checked before any file is read).
    ``on_file``: called with each row as it is written (the command line's progress line).
    """
    parse_spec(spec)
    opts = fit_options("fit_many", None, options)
    files = [str(f) for f in files]
    if not files:
        raise ValueError("fit_many(files=...): no files given")
    outdir = pathlib.Path(outdir)
    if not outdir.is_dir():
        if not outdir.parent.is_dir():
            raise FileNotFoundError(f"{outdir}: the parent folder '{outdir.parent}' does not exist")
        outdir.mkdir()
    for name in (TABLE_JSONL, TABLE_CSV):
        check_output_file(outdir / name)
    rows: dict[tuple, dict] = {} if redo else {_key(r): r for r in read_results(outdir)}
    previous = dict(rows)
    order = []
    for path, model_name in zip(files, _model_names(files)):
        key = (str(pathlib.Path(path).resolve()), str(parse_spec(spec)), opts.loss, opts.energy, bool(rgb))
        order.append(key)
        done = previous.get(key)
        if done is not None and done.get("result") != "error" and isinstance(done.get("model"), str) \
                and (outdir / pathlib.Path(done["model"]).name).is_file():
            if on_file is not None:
                on_file({**done, "skipped": True})
            continue
        model = outdir / model_name
        row = {"file": key[0], "spec": key[1], "loss": key[2], "energy": key[3], "rgb": key[4]}
        t0 = time.perf_counter()
        try:
            summary = fit_file(path, spec, model, options=opts, rgb=rgb)
        except (ValueError, TypeError, OSError) as err:  # this file alone fails; the library goes on
            text = str(err).splitlines()[0] if str(err) else type(err).__name__
            if isinstance(err, OSError) and err.filename and str(err.filename) not in text:
                text = f"{err.filename}: {text}"
            row.update(result="error", converged=False, rel_rmse=None, max_albedo=None, n_samples=None,
                       time_s=time.perf_counter() - t0, model=None, message=text, warning=None)
        else:
            row.update(result=summary["result"], converged=summary["converged"],
                       rel_rmse=_finite(summary["rel_rmse"]), max_albedo=[_finite(a) for a in summary["max_albedo"]],
                       n_samples=summary["n_samples"],
                       time_s=time.perf_counter() - t0, model=str(model), message=summary["message"],
                       warning=summary["quality_warning"])
        rows[key] = row
        _write_tables(outdir, [rows[k] for k in order] + [r for k, r in rows.items() if k not in order])
        if on_file is not None:
            on_file(row)
    _write_tables(outdir, [rows[k] for k in order] + [r for k, r in rows.items() if k not in order])
    return [rows[k] for k in order]
