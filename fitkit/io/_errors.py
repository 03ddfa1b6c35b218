"""The one error type of the readers: a malformed file, located precisely."""

from __future__ import annotations


class FormatError(ValueError):
    """A file that does not follow its format.

    The message always names the file, where in it the problem is (line, column,
    record or byte offset) and what was expected, so a user can open the file at
    that spot. It is a ``ValueError``, so ``except ValueError`` catches it.

    Attributes
    ----------
    path : str
        The file.
    where : str
        ``"line 12, column 'theta_o'"``, ``"record 7 (line 20)"``, ``"byte offset 12"``...
    expected, found : str
        What the format requires there and what the file holds.
    """

    def __init__(self, path, where: str, expected: str, found: str, hint: str = ""):
        self.path = str(path)
        self.where = where
        self.expected = expected
        self.found = found
        message = f"{self.path}: {where}: expected {expected}, found {found}"
        if hint:
            message += f" ({hint})"
        super().__init__(message)


def read_text(path) -> str:
    """A text file's content as UTF-8; a byte that is not UTF-8 (or a NUL) is a ``FormatError`` naming its offset.

    A leading UTF-8 byte-order mark (spreadsheets write one) is dropped.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    utf16 = "a UTF-16 file: save it as UTF-8" if data[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise FormatError(path, f"byte offset {err.start} (line {line})", "UTF-8 text",
                          f"byte 0x{data[err.start]:02x}", hint=utf16) from None
    if "\x00" in text:
        at = text.index("\x00")
        raise FormatError(path, f"byte offset {len(text[:at].encode())} (line {text.count(chr(10), 0, at) + 1})",
                          "UTF-8 text", "a NUL byte", hint="UTF-16 or binary data?")
    return text[1:] if text.startswith("\ufeff") else text


def numeric_rows(path, rows, width: int, names) -> "np.ndarray":
    """Rows of number cells as a float64 array (N, width); a ``FormatError`` names the line and column.

    ``rows`` holds ``(line number, cells)``; every row must have exactly ``width`` finite numbers,
    named by ``names`` in the messages.
    """
    import numpy as np

    for number, cells in rows:
        if len(cells) != width:
            raise FormatError(path, f"line {number}", f"{width} numbers ({', '.join(names)})", f"{len(cells)} values")
    try:
        table = np.array([cells for _, cells in rows], dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        for number, cells in rows:
            for name, cell in zip(names, cells):
                try:
                    float(cell)
                except ValueError:
                    raise FormatError(path, f"line {number}, column {name!r}", "a number", repr(cell)) from None
        raise  # pragma: no cover
    bad = ~np.isfinite(table)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise FormatError(path, f"line {rows[r][0]}, column {names[c]!r}", "a finite number", repr(rows[r][1][c]))
    return table
