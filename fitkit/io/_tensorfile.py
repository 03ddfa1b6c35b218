"""Mitsuba's ``tensor_file`` container (the layout of RGL's ``.bsdf`` files), read without trusting it.

Layout (Mitsuba 3, ``src/core/tensor.cpp``; every integer little-endian):

- 12 bytes ``tensor_file\\0``, 2 bytes version (1, 0), ``uint32`` field count;
- per field: ``uint16`` name length, the name (UTF-8), ``uint16`` rank, ``uint8`` type code,
  ``uint64`` byte offset of the data, ``rank × uint64`` shape;
- the data of each field at its offset, C order.

Type codes are Mitsuba's ``Struct::Type``: 1 uint8, 2 int8, 3 uint16, 4 int16, 5 uint32,
6 int32, 7 uint64, 8 int64, 9 float16, 10 float32, 11 float64.

Every count, rank, shape and offset is checked against the file's size before a byte of
field data is copied, so a hostile header cannot make the reader allocate more than the
file holds.
"""

from __future__ import annotations

import dataclasses
import pathlib
import struct

import numpy as np

from ._errors import FormatError

__all__ = ["MAGIC", "TensorField", "read_tensor_file"]

MAGIC = b"tensor_file\x00"
_TYPES = {1: "<u1", 2: "<i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<u8", 8: "<i8",
          9: "<f2", 10: "<f4", 11: "<f8"}
_MAX_FIELDS = 1024
_MAX_RANK = 16
_MAX_NAME = 1024


@dataclasses.dataclass(frozen=True)
class TensorField:
    """One named field: its NumPy array (read-only copy) and where it sat in the file."""

    name: str
    data: np.ndarray
    offset: int


def read_tensor_file(path) -> dict[str, TensorField]:
    """The fields of a tensor file by name.

    Raises
    ------
    FormatError (a ValueError)
        Naming the file, the byte offset and the field: wrong magic or version, a header
        cut short, an unknown type code, a shape whose size overflows or whose data runs
        past the end of the file, a field named twice.
    """
    path = pathlib.Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(18)
        if len(head) < 12 or head[:12] != MAGIC:
            raise FormatError(path, "byte offset 0", "the magic 'tensor_file\\0' of a Mitsuba/RGL tensor file",
                              repr(head[:12]))
        if len(head) < 18:
            raise FormatError(path, "byte offset 12", "the version and field count (6 bytes)",
                              f"end of file after {len(head)} bytes")
        version = (head[12], head[13])
        if version != (1, 0):
            raise FormatError(path, "byte offset 12", "tensor file version 1.0", f"version {version[0]}.{version[1]}")
        (count,) = struct.unpack("<I", head[14:18])
        # The smallest field entry is 2 + 1 + 2 + 1 + 8 bytes: a count the file cannot hold is refused here.
        if count > _MAX_FIELDS or 18 + 14 * count > size:
            raise FormatError(path, "byte offset 14", f"a field count the file's {size} bytes can hold "
                              f"(at most {min(_MAX_FIELDS, max(0, (size - 18) // 14))})", str(count))
        # The header is at most count × (2 + name + 2 + 1 + 8 + 8 × rank) bytes: read no more than that.
        header = head + fh.read(min(size, 18 + count * (13 + _MAX_NAME + 8 * _MAX_RANK)) - 18)
        pos = 18
        entries = []

        def take(n: int, what: str) -> bytes:
            nonlocal pos
            if pos + n > len(header):
                raise FormatError(path, f"byte offset {pos}", f"{what} ({n} bytes)", "the end of the file")
            out = header[pos:pos + n]
            pos += n
            return out

        for k in range(count):
            start = pos
            (length,) = struct.unpack("<H", take(2, f"the name length of field {k + 1}"))
            if not 1 <= length <= _MAX_NAME:
                raise FormatError(path, f"byte offset {start}", f"a field name of 1..{_MAX_NAME} bytes",
                                  f"length {length}")
            raw = take(length, f"the name of field {k + 1}")
            try:
                name = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise FormatError(path, f"byte offset {start + 2}", "a UTF-8 field name", repr(raw[:40])) from None
            (rank,) = struct.unpack("<H", take(2, f"the rank of field {name!r}"))
            (code,) = struct.unpack("<B", take(1, f"the type of field {name!r}"))
            (offset,) = struct.unpack("<Q", take(8, f"the offset of field {name!r}"))
            if rank > _MAX_RANK:
                raise FormatError(path, f"byte offset {start}, field {name!r}", f"a rank of at most {_MAX_RANK}",
                                  str(rank))
            shape = struct.unpack(f"<{rank}Q", take(8 * rank, f"the shape of field {name!r}"))
            if code not in _TYPES:
                raise FormatError(path, f"byte offset {start}, field {name!r}",
                                  "a type code 1..11 (Mitsuba Struct::Type)", str(code))
            itemsize = np.dtype(_TYPES[code]).itemsize
            n = 1
            for d in shape:
                n *= d
                if n * itemsize > size:  # overflow-safe: Python ints, checked as they grow
                    break
            if n * itemsize > size or offset > size or offset + n * itemsize > size:
                raise FormatError(path, f"byte offset {start}, field {name!r}",
                                  f"data inside the file's {size} bytes",
                                  f"shape {list(shape)} of {itemsize}-byte values at offset {offset}")
            if any(e[0] == name for e in entries):
                raise FormatError(path, f"byte offset {start}", "each field named once", f"a second {name!r}")
            entries.append((name, code, offset, tuple(int(d) for d in shape)))
        fields = {}
        for name, code, offset, shape in entries:
            fh.seek(offset)
            count_items = int(np.prod(shape, dtype=np.int64)) if shape else 1
            data = np.frombuffer(fh.read(count_items * np.dtype(_TYPES[code]).itemsize), dtype=_TYPES[code])
            fields[name] = TensorField(name, data.reshape(shape), offset)
    return fields
