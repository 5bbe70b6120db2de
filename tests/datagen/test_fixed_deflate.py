"""Hand-written fixed-Huffman deflate blocks of constant PNG rows decode to those rows."""

import zlib

import numpy as np
import pytest

from masslift.datagen.fixed_deflate import MAX_DISTANCE, rows_block

FINAL = b"\x03\x00"  # an empty final block


def _rows(first_row, n_zero, row_bytes, filter_type=2) -> bytes:
    head = b"" if first_row is None else bytes([filter_type]) + first_row
    return head + (bytes([filter_type]) + bytes(row_bytes)) * n_zero


@pytest.mark.parametrize("row_bytes", [1, 2, 3, 80, 257, 258, 259, 1280, 1920])
@pytest.mark.parametrize("n_zero", [0, 1, 2, 3, 5, 64, 129])
def test_blocks_decode_to_their_rows(row_bytes, n_zero):
    rng = np.random.default_rng(row_bytes * 1000 + n_zero)
    firsts = [
        None,
        bytes([255]) * row_bytes,  # white
        bytes([10, 20, 30] * row_bytes)[:row_bytes],  # a colour: period 3
        rng.integers(0, 256, row_bytes, dtype=np.uint8).tobytes(),  # no short period
    ]
    for first in firsts:
        if first is None and n_zero == 0:
            assert rows_block(None, 0, row_bytes, 2) == b""
            continue
        block = rows_block(first, n_zero, row_bytes, 2)
        assert zlib.decompress(block + FINAL, -15) == _rows(first, n_zero, row_bytes)


def test_blocks_join_byte_aligned():
    parts = [(bytes([255]) * 1920, 0), (None, 1), (None, 64), (None, 4)]
    stream = b"".join(rows_block(first, n, 1920, 2) for first, n in parts) + FINAL
    expected = b"".join(_rows(first, n, 1920) for first, n in parts)
    assert zlib.decompress(stream, -15) == expected


def test_zero_rows_cost_a_few_bits_each():
    # 512 rows of 1921 bytes: about 20 bytes a row (ISA-L's block took ~23 and a code table).
    assert len(rows_block(None, 512, 1920, 2)) < 512 * 21


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="3-byte row, not 4"):
        rows_block(b"abc", 1, 4, 2)
    with pytest.raises(ValueError, match="too long"):
        rows_block(None, 2, MAX_DISTANCE, 2)
