"""Fast, allocation-light encode/decode of the fixed-size ``unitree_hg`` messages, and their CRC.

cyclonedds-python decodes a ``LowState_`` (35 nested motor structs) field by field in Python,
about 0.7 ms per message: a third of a 500 Hz period. These structs hold only fixed-size
primitives of at most 4 bytes, so their CDR body has a fixed byte layout, identical in XCDR1 and
XCDR2 except for the 4-byte length header XCDR2 puts before an array of structs. This module
derives the layouts from the IDL classes in :mod:`rapt.serve.idl` (the one definition of the
messages):

- the **C layout** (natural alignment, what a C++ ``LowState_`` looks like in memory), as a
  numpy structured dtype: decoded messages are records of it, and Unitree's CRC covers it;
- the **CDR layout** (each primitive aligned to its size from the start of the body), as a byte
  index map onto the C layout.

Decoding is one fancy-index copy of the body into a C-layout record; encoding is the reverse.
"""

from __future__ import annotations

import typing
from functools import cache

import numpy as np

from rapt.serve import idl

_PRIM = {"uint8": "u1", "byte": "u1", "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4",
         "float32": "<f4", "bool": "u1"}  # fmt: skip
CDR_LE_HEADERS = (b"\x00\x01", b"\x00\x07")
"""Encapsulation ids of little-endian plain CDR (XCDR1) and plain CDR2 (XCDR2)."""
_HEADER = b"\x00\x01\x00\x00"


def _hints(cls) -> dict:
    from cyclonedds.idl._type_normalize import get_extended_type_hints

    return get_extended_type_hints(cls)


def _leaf(t) -> tuple[str, int] | None:
    """(numpy code, count) for a primitive or an array of primitives; None for a struct."""
    if typing.get_origin(t) is typing.Annotated:
        return _PRIM[t.__metadata__[0]], 1
    if t is bool:
        return "u1", 1
    if hasattr(t, "subtype") and hasattr(t, "length"):
        inner = _leaf(t.subtype)
        return None if inner is None else (inner[0], inner[1] * t.length)
    return None


@cache
def c_dtype(cls) -> np.dtype:
    """The C struct layout of an IDL struct as an aligned numpy dtype (field order preserved)."""
    fields = []
    for name, t in _hints(cls).items():
        leaf = _leaf(t)
        if leaf is not None:
            code, n = leaf
            fields.append((name, code) if n == 1 else (name, code, (n,)))
        elif hasattr(t, "subtype"):
            fields.append((name, c_dtype(t.subtype), (t.length,)))
        else:
            fields.append((name, c_dtype(t)))
    return np.dtype(fields, align=True)


def _walk(dt: np.dtype, c_off: int, cdr_off: int, c_idx: list, cdr_idx: list, v2: bool) -> int:
    """Map each primitive byte of ``dt`` (at C offset c_off) to its CDR offset; returns the end."""
    for name in dt.names:
        sub, off = dt.fields[name][:2]
        base, shape = (sub.subdtype if sub.subdtype else (sub, ()))
        n = int(np.prod(shape)) if shape else 1
        if v2 and shape and base.names:  # XCDR2 DHEADER: byte length of the array
            cdr_off = (cdr_off + 3) // 4 * 4 + 4
        for k in range(n):
            c0 = c_off + off + k * base.itemsize
            if base.names:
                cdr_off = _walk(base, c0, cdr_off, c_idx, cdr_idx, v2)
            else:
                size = base.itemsize
                cdr_off = (cdr_off + size - 1) // size * size
                c_idx.extend(range(c0, c0 + size))
                cdr_idx.extend(range(cdr_off, cdr_off + size))
                cdr_off += size
    return cdr_off


@cache
def byte_map(cls, v2: bool = False) -> tuple[np.ndarray, np.ndarray, int]:
    """(C byte offsets, CDR body byte offsets, CDR body length) of every primitive byte."""
    c_idx: list[int] = []
    cdr_idx: list[int] = []
    end = _walk(c_dtype(cls), 0, 0, c_idx, cdr_idx, v2)
    return np.array(c_idx, np.intp), np.array(cdr_idx, np.intp), end


def _bytes(rec: np.ndarray) -> np.ndarray:
    """The record's memory as a writable uint8 view (a 0-d record reshaped, not copied)."""
    return rec.reshape(1).view(np.uint8)


def empty(cls) -> np.ndarray:
    """A zeroed C-layout record array of shape () for message type ``cls``."""
    return np.zeros((), c_dtype(cls))


def decode(cls, payload: bytes | memoryview) -> np.ndarray:
    """A serialized sample (4-byte encapsulation header + CDR body) -> C-layout record.

    Raises:
        ValueError: for big-endian data or a payload shorter than the type (not a ``cls``).
    """
    raw = np.frombuffer(payload, np.uint8)
    if bytes(raw[:2]) not in CDR_LE_HEADERS:
        raise ValueError(
            f"{cls.__name__}: encapsulation {bytes(raw[:2]).hex()} is not little-endian CDR; "
            "decode it with the cyclonedds type instead"
        )
    c_idx, cdr_idx, end = byte_map(cls, bytes(raw[:2]) == CDR_LE_HEADERS[1])
    if raw.size - 4 < end:
        raise ValueError(f"{cls.__name__}: {raw.size - 4} bytes of body, the type needs {end}")
    rec = empty(cls)
    _bytes(rec)[c_idx] = raw[4:][cdr_idx]
    return rec


def encode(cls, rec: np.ndarray) -> bytes:
    """A C-layout record -> serialized sample (XCDR1 little-endian header + body, 4-aligned)."""
    c_idx, cdr_idx, end = byte_map(cls)
    body = np.zeros((end + 3) // 4 * 4, np.uint8)
    body[cdr_idx] = _bytes(rec)[c_idx]
    return _HEADER + body.tobytes()


# ---- Unitree's CRC -----------------------------------------------------------------------
# CRC-32 with polynomial 0x04C11DB7, initial value 0xFFFFFFFF, no reflection, no final XOR
# (CRC-32/MPEG-2), fed the struct as little-endian 32-bit words, most significant bit first, over
# every word but the last (the crc field itself). binascii's CRC-32 is the reflected form of the
# same polynomial, so we reflect the input bits and the result to use it.

_REV8 = np.array([int(f"{b:08b}"[::-1], 2) for b in range(256)], np.uint8)


def _rev32(x: int) -> int:
    return int(f"{x:032b}"[::-1], 2)


def crc32_words(words: np.ndarray) -> int:
    """Unitree's CRC of a sequence of uint32 words."""
    import binascii

    be = np.asarray(words, "<u4").astype(">u4").view(np.uint8)
    return _rev32(binascii.crc32(_REV8[be].tobytes()) ^ 0xFFFFFFFF)


def crc32_reference(words) -> int:
    """The same CRC, bit by bit as the robot's firmware computes it (slow; for tests)."""
    crc, poly = 0xFFFFFFFF, 0x04C11DB7
    for w in words:
        w = int(w)
        for bit in range(31, -1, -1):
            top = crc & 0x80000000
            crc = (crc << 1) & 0xFFFFFFFF
            if top:
                crc ^= poly
            if (w >> bit) & 1:
                crc ^= poly
    return crc


def crc_of(rec: np.ndarray) -> int:
    """The CRC a ``LowState_`` / ``LowCmd_`` record should carry in its ``crc`` field."""
    words = _bytes(rec).view("<u4")
    return crc32_words(words[:-1])


def seal(rec: np.ndarray) -> np.ndarray:
    """Set the record's ``crc`` field (in place) and return it."""
    rec["crc"] = crc_of(rec)
    return rec


def crc_ok(rec: np.ndarray) -> bool:
    return int(rec["crc"]) == crc_of(rec)


LOWSTATE, LOWCMD = idl.LowState_, idl.LowCmd_
