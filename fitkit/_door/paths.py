"""The paths a command reads and writes, checked before any work: the data file exists and is a file; each
output's folder exists, its target can be replaced (``fitkit._atomic.check_target``: absent, or a regular
file that is not a link), its format is known and its symbol prefix valid; a report folder is new, empty or
a fitkit report.

``fitkit.fit_file`` runs :func:`check_fit_outputs` before reading the data; the command line runs it before
loading JAX.
"""

from __future__ import annotations

import os
import pathlib

from .._atomic import OutputError, check_target
from .._validate import validate_method
from .names import check_name, name_from_path

#: the source formats of ``fitkit.export`` (generated code; each takes a symbol prefix)
SOURCE_FORMATS = ("c", "glsl", "hlsl", "mitsuba")
#: every format an export can write
EXPORT_FORMATS = (*SOURCE_FORMATS, "exr", "json")
#: file extension → export format
EXTENSIONS = {".h": "c", ".glsl": "glsl", ".hlsl": "hlsl", ".py": "mitsuba", ".exr": "exr", ".json": "json"}
#: the files a report folder holds (``write_report``, besides its PNG and EXR images); a folder with anything
#: else is not replaced
REPORT_FILES = ("index.html", "report.json")


def existing_data_file(path) -> pathlib.Path:
    """The path, or a one-line error: a folder, or nothing there."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, not a data file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return path


def export_format(path, format: str | None = None) -> str:
    """``format``, or the format of ``path``'s extension (ValueError naming the path when it has none)."""
    if format is not None:
        return validate_method(format, EXPORT_FORMATS, "write", "format")
    path = pathlib.Path(path)
    if path.suffix.lower() not in EXTENSIONS:
        raise ValueError(f"{path}: cannot infer the export format from extension {path.suffix!r}; use one of "
                         f"{sorted(EXTENSIONS)} or pass format= (one of {sorted(EXPORT_FORMATS)})")
    return EXTENSIONS[path.suffix.lower()]


def parse_export_target(text: str) -> tuple[str, pathlib.Path]:
    """``"c:paint.h"`` → ("c", Path("paint.h")); a bare path takes its format from the extension."""
    fmt, sep, path = text.partition(":")
    if sep and fmt in EXPORT_FORMATS:
        return fmt, pathlib.Path(path)
    path = pathlib.Path(text)
    if path.suffix.lower() not in EXTENSIONS:
        raise ValueError(f"--export {text!r}: expected FORMAT:PATH (FORMAT one of "
                         f"{sorted(EXPORT_FORMATS)}) or a path ending in {sorted(EXTENSIONS)}")
    return EXTENSIONS[path.suffix.lower()], path


def check_export_output(path, format: str | None = None, name: str | None = None) -> tuple[str, str]:
    """(format, symbol prefix) of an export to ``path``, after checking the format, the prefix (source
    formats), the folder and the target."""
    path = pathlib.Path(path)
    fmt = export_format(path, format)
    name = name_from_path(path) if name is None else name
    if fmt in SOURCE_FORMATS:
        check_name(name)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: output folder '{path.parent}' does not exist")
    check_target(path)
    return fmt, name


def is_report_folder(path) -> bool:
    """True for an empty folder or one fitkit's ``write_report`` wrote (its index.html, report.json, PNG and EXR
    files, nothing else): the only folders a new report may replace."""
    names = [p.name for p in pathlib.Path(path).iterdir()]
    if not names:
        return True
    return all(n in REPORT_FILES or n.endswith((".png", ".exr")) for n in names) and "report.json" in names


def check_report_folder(report, option: str = "--report") -> pathlib.Path:
    """``report`` as a Path once its parent exists and it is new, empty or a fitkit report (never a link);
    errors name ``option``."""
    rp = pathlib.Path(report)
    if not rp.resolve().parent.is_dir():
        raise FileNotFoundError(f"{report}: {option} parent folder '{rp.parent}' does not exist")
    if os.path.lexists(rp) and (rp.is_symlink() or not rp.is_dir() or not is_report_folder(rp)):
        raise OutputError(rp, f"{option} folder exists and is not a fitkit report (nor empty); refusing to "
                              "replace it (choose a new folder)")
    return rp


def check_output_file(path, option: str = "-o/--output") -> pathlib.Path:
    """An output file's folder exists and its target can be replaced."""
    path = pathlib.Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: {option} folder '{path.parent}' does not exist")
    return check_target(path)


def check_fit_outputs(output, export=(), export_name: str | None = None, report=None):
    """Every output of a fit checked before the fit (a bad one must not cost the fit nor replace the model
    file): the model file's folder and target, each ``--export`` target (format, folder, prefix, target) and
    the report folder. Returns the parsed export targets as (format, path)."""
    output = pathlib.Path(output)
    if not output.parent.is_dir():
        raise FileNotFoundError(f"{output}: output folder '{output.parent}' does not exist")
    targets = [parse_export_target(t) for t in (export or [])]
    for fmt, path in targets:
        if not path.parent.is_dir():
            raise FileNotFoundError(f"{path}: --export folder '{path.parent}' does not exist")
        if fmt in SOURCE_FORMATS:
            check_name(name_from_path(path) if export_name is None else export_name)
    if report is not None:
        check_report_folder(report)
    for path in [output] + [p for _, p in targets]:
        check_target(path)  # not a device, FIFO, folder or link
    return targets
