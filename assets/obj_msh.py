"""The OBJ meshes that assets/writer.py writes, as MuJoCo's binary MSH, for render scenes.

MuJoCo's OBJ reader took ~0.9 ms of a render scene's ~2.3 ms compile (a line reader and a
long-double parse per number); its MSH reader copies arrays. :func:`obj_to_msh` reads the
subset the writer produces (``v x y z``, ``vt u v``, triangles ``a b c`` or ``a/a b/b c/c``,
comments and blank lines) in one compiled pass and returns None for anything else, so that the
caller hands MuJoCo the OBJ file itself. The arrays are those MuJoCo's OBJ reader makes: float32
vertices and texture coordinates with v flipped (1 - v), one texture coordinate per vertex; the
tests compare the compiled models. MuJoCo calls MSH a legacy format: those tests are also what
would show a MuJoCo release that stopped reading it.

MSH layout (little-endian): int32 nvertex, nnormal, ntexcoord, nface, then float32
vertex (nvertex, 3), normal (nnormal, 3), texcoord (ntexcoord, 2) and int32 face (nface, 3).
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)

# Exact powers of ten: a decimal with at most 15 significant digits and at most 22 decimals,
# divided by one of these, is the correctly rounded double (one IEEE division of exact values).
_POW10 = np.array([10.0**k for k in range(23)])
_MAX_MANTISSA = 2**53  # integers below this are exact doubles


@_jit
def _skip_blanks(buf, i, n):
    while i < n and (buf[i] == 32 or buf[i] == 9 or buf[i] == 13):
        i += 1
    return i


@_jit
def _parse_float(buf, i, n, pow10):
    """(value, next index, ok) of the decimal number at ``buf[i:]`` (after blanks)."""
    i = _skip_blanks(buf, i, n)
    negative = False
    if i < n and (buf[i] == 45 or buf[i] == 43):  # - +
        negative = buf[i] == 45
        i += 1
    mantissa, n_digits, n_decimals = 0, 0, 0
    while i < n and 48 <= buf[i] <= 57:
        mantissa = mantissa * 10 + (buf[i] - 48)
        n_digits += 1
        i += 1
    if i < n and buf[i] == 46:  # .
        i += 1
        while i < n and 48 <= buf[i] <= 57:
            mantissa = mantissa * 10 + (buf[i] - 48)
            n_digits += 1
            n_decimals += 1
            i += 1
    # Exponents, long mantissas or many decimals: not what the writer writes.
    if n_digits == 0 or n_digits > 15 or n_decimals > 22 or mantissa >= _MAX_MANTISSA:
        return 0.0, i, False
    if i < n and not (buf[i] == 32 or buf[i] == 9 or buf[i] == 13 or buf[i] == 10):
        return 0.0, i, False
    value = mantissa / pow10[n_decimals]
    return (-value if negative else value), i, True


@_jit
def _parse_floats(buf, i, n, out, pow10):
    """(next index, ok): ``len(out)`` numbers from ``buf[i:]`` into float32 ``out``."""
    for a in range(out.shape[0]):
        x, i, ok = _parse_float(buf, i, n, pow10)
        if not ok:
            return i, False
        out[a] = np.float32(x)
    return i, True


@_jit
def _parse_index(buf, i, n):
    """(index, next index, ok) of the positive integer at ``buf[i:]`` (no blanks skipped)."""
    value, n_digits = 0, 0
    while i < n and 48 <= buf[i] <= 57 and n_digits < 10:
        value = value * 10 + (buf[i] - 48)
        n_digits += 1
        i += 1
    return value, i, n_digits > 0 and value > 0


@_jit
def _line_end(buf, i, n):
    while i < n and buf[i] != 10:
        i += 1
    return i


@_jit
def _parse_obj(buf, pow10):
    """(ok, vertices (V, 3) float32, texcoords (T, 2) float32, faces (F, 3) int32)."""
    n = buf.shape[0]
    n_lines = 1
    for k in range(n):
        n_lines += buf[k] == 10
    vert = np.empty((n_lines, 3), np.float32)
    tex = np.empty((n_lines, 2), np.float32)
    face = np.empty((n_lines, 3), np.int32)
    nv, nt, nf = 0, 0, 0
    face_tex = -1  # -1 unknown, 0 faces without texture indices, 1 with
    fail = (False, vert[:0], tex[:0], face[:0])
    i = 0
    while i < n:
        i = _skip_blanks(buf, i, n)
        if i >= n:
            break
        c = buf[i]
        nxt = buf[i + 1] if i + 1 < n else 10
        if c == 10:
            i += 1
            continue
        if c == 35:  # a comment
            i = _line_end(buf, i, n) + 1
            continue
        if c == 118 and (nxt == 32 or nxt == 9):  # v
            i, ok = _parse_floats(buf, i + 1, n, vert[nv], pow10)
            if not ok:
                return fail
            nv += 1
        elif c == 118 and nxt == 116:  # vt
            i, ok = _parse_floats(buf, i + 2, n, tex[nt], pow10)
            if not ok:
                return fail
            tex[nt, 1] = np.float32(1.0) - tex[nt, 1]  # MuJoCo flips OBJ's v
            nt += 1
        elif c == 102 and (nxt == 32 or nxt == 9):  # f
            i += 1
            for a in range(3):
                i = _skip_blanks(buf, i, n)
                v, i, ok = _parse_index(buf, i, n)
                if not ok:
                    return fail
                has_tex = 0
                if i < n and buf[i] == 47:  # a/b: only with b == a
                    t, i, ok = _parse_index(buf, i + 1, n)
                    if not ok or t != v:
                        return fail
                    has_tex = 1
                if face_tex == -1:
                    face_tex = has_tex
                elif has_tex != face_tex:
                    return fail
                face[nf, a] = v - 1
            nf += 1
        else:  # o, g, s, usemtl, vn, quads' lines, ...: MuJoCo's own reader decides
            return fail
        i = _skip_blanks(buf, i, n)
        if i < n and buf[i] != 10:  # more on the line (a quad, a fourth coordinate)
            return fail
        i += 1
    # MuJoCo 3.x refuses MSH files of fewer than 4 vertices: its OBJ reader says why.
    if nv < 4 or nf == 0 or (face_tex == 1 and nt != nv) or (face_tex != 1 and nt != 0):
        return fail
    for k in range(nf):
        for a in range(3):
            if face[k, a] >= nv:
                return fail
    return True, vert[:nv], tex[:nt], face[:nf]


def obj_to_msh(data: bytes) -> bytes | None:
    """MSH bytes of the OBJ text ``data``, or None if it is not the subset read here."""
    ok, vert, tex, face = _parse_obj(np.frombuffer(data, dtype=np.uint8), _POW10)
    if not ok:
        return None
    header = np.array([len(vert), 0, len(tex), len(face)], dtype="<i4")
    arrays = (header, vert.astype("<f4", copy=False), tex.astype("<f4", copy=False),
              face.astype("<i4", copy=False))  # fmt: skip
    return b"".join(a.tobytes() for a in arrays)


def warm_up() -> None:
    """Compile (or load from numba's cache) the parser before it is timed."""
    obj_to_msh(
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nf 1/1 2/2 3/3\n"
    )
