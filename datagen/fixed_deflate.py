"""Deflate blocks of constant PNG rows, written by hand with the fixed Huffman codes.

The rows above and below an object are the same in every view: an "Up"-filtered first row
(the fill itself) and rows that filter to zeros. :func:`rows_block` encodes them as one
fixed-Huffman block (RFC 1951, 3.2.6) of literals and long back-references, ended by an empty
stored block so that it is byte-aligned and blocks can be joined. It has no code table to
carry: ISA-L's blocks of the same rows began with ~120 bytes of one, which made joining many
of them cost space. The bytes depend on nothing but the arguments.
"""

from __future__ import annotations

import functools

_LENGTH_BASE = (3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83,
                99, 115, 131, 163, 195, 227, 258)  # fmt: skip
_LENGTH_EXTRA = (0,) * 8 + (1,) * 4 + (2,) * 4 + (3,) * 4 + (4,) * 4 + (5,) * 4 + (0,)
_DIST_BASE = (1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769,
              1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577)  # fmt: skip
_DIST_EXTRA = (0, 0) + tuple((k - 2) // 2 for k in range(2, 30))
MAX_MATCH, MAX_DISTANCE = 258, 32768
# After the end-of-block code: an empty, non-final stored block (BFINAL 0, BTYPE 00, then
# zero bits to the byte boundary and LEN 0, NLEN 0xFFFF) aligns the stream to a byte.
_ALIGN_HEADER = "000"
_ALIGN_TAIL = b"\x00\x00\xff\xff"
_MAX_PERIOD = 16  # fill rows repeat one pixel (at most 6 bytes)


def _code(value: int, n_bits: int) -> str:
    """A Huffman code in stream order: most significant bit first."""
    return format(value, f"0{n_bits}b")


def _extra(value: int, n_bits: int) -> str:
    """Extra bits in stream order: least significant bit first."""
    return format(value, f"0{n_bits}b")[::-1] if n_bits else ""


@functools.lru_cache(maxsize=512)
def _literal(byte: int) -> str:
    return _code(0x30 + byte, 8) if byte < 144 else _code(0x190 + byte - 144, 9)


@functools.lru_cache(maxsize=512)
def _match(length: int, distance: int) -> str:
    """One back-reference: 3 <= length <= 258, 1 <= distance <= 32768."""
    i = max(k for k, base in enumerate(_LENGTH_BASE) if base <= length)
    code = 257 + i
    bits = _code(code - 256, 7) if code < 280 else _code(0xC0 + code - 280, 8)
    bits += _extra(length - _LENGTH_BASE[i], _LENGTH_EXTRA[i])
    j = max(k for k, base in enumerate(_DIST_BASE) if base <= distance)
    return bits + _code(j, 5) + _extra(distance - _DIST_BASE[j], _DIST_EXTRA[j])


def _copy(length: int, distance: int, data: bytes) -> str:
    """``length`` bytes that repeat those ``distance`` back (``data`` holds them, for the
    literals of copies too short to be references)."""
    chunks = [MAX_MATCH] * (length // MAX_MATCH)
    rest = length % MAX_MATCH
    if rest >= 3:
        chunks.append(rest)
    elif rest and chunks:  # no reference is shorter than 3: borrow from the one before
        chunks[-1] -= 3 - rest
        chunks.append(3)
    elif rest:
        return "".join(_literal(b) for b in data[-rest:])
    return "".join(_match(c, distance) for c in chunks)


def _row(row: bytes, filter_type: int) -> str:
    """One scanline: the filter byte, the row's shortest period (up to 16 bytes; else the
    whole row) as literals, then a copy."""
    periods = range(1, min(_MAX_PERIOD, len(row)) + 1)
    period = next((p for p in periods if row[p:] == row[:-p]), len(row))
    bits = _literal(filter_type) + "".join(_literal(b) for b in row[:period])
    # The copy starts inside the row: byte i repeats byte i - period.
    return bits + (_copy(len(row) - period, period, row) if len(row) > period else "")


def rows_block(first_row: bytes | None, n_zero: int, row_bytes: int, filter_type: int) -> bytes:
    """A non-final deflate block, byte-aligned, of ``first_row`` (if given) and then ``n_zero``
    rows of ``row_bytes`` zeros, every row led by ``filter_type``; b"" if there is nothing."""
    if first_row is None and n_zero == 0:
        return b""
    if first_row is not None and len(first_row) != row_bytes:
        raise ValueError(f"rows_block: a {len(first_row)}-byte row, not {row_bytes}")
    if row_bytes + 1 > MAX_DISTANCE:
        raise ValueError(f"rows_block: rows of {row_bytes} bytes are too long to repeat")
    bits = "010"  # BFINAL 0, then BTYPE 01 (fixed codes), least significant bit first
    if first_row is not None:
        bits += _row(first_row, filter_type)
    if n_zero:
        bits += _row(bytes(row_bytes), filter_type)
        zero_row = bytes([filter_type]) + bytes(row_bytes)
        # Every further row repeats the one before it.
        bits += _copy((n_zero - 1) * (row_bytes + 1), row_bytes + 1, zero_row * 2)
    bits += _code(0, 7) + _ALIGN_HEADER  # end of block, then the empty stored block
    bits += "0" * (-len(bits) % 8)
    # The stream's first bit is the least significant bit of its first byte.
    return int(bits[::-1], 2).to_bytes(len(bits) // 8, "little") + _ALIGN_TAIL
