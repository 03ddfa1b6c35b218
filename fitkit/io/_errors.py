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
