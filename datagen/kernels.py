"""Compiled per-pixel loops of the datagen hot path (numba, no fastmath: bit-identical to numpy).

Each view used to go through ~60 small numpy calls (box scan, depth linearisation, white
background, millimetres, PNG filtering), each allocating temporaries: together they took longer
than encoding. Here each step is one pass over the object's box. Functions are compiled on
first use and cached on disk (numba ``cache=True``); :func:`warm_up` does that up front, so a
worker pays for it at start-up rather than inside its first object.

Buffers read back from OpenGL are bottom-up: image row ``r`` is buffer row ``H - 1 - r``.
"""

from __future__ import annotations

import numba
import numpy as np

from masslift.assets import obj_msh

# error_model="numpy": division by zero gives inf (as in numpy) instead of a Python exception,
# whose checks stop LLVM from vectorising the loops (2.7x slower depth linearisation).
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def projected_box(geom_xpos, geom_xmat, ids, aabb, T_world_cam, K, h, w):
    """Pixel box ``(r0, r1, c0, c1)`` holding the images of the geoms' bounding boxes.

    geom_xpos (ngeom, 3), geom_xmat (ngeom, 9), ids (G,), aabb (G, 6) centre and half sizes in
    each geom's frame, T_world_cam (4, 4) OpenCV axes, K (3, 3). Returns ``r0 = -1`` when a
    corner lies on or behind the image plane, where the pinhole projection bounds nothing.
    One pixel of margin on each side absorbs rounding in the rasteriser.
    """
    if ids.shape[0] == 0:
        return 0, 0, 0, 0
    u_min, u_max, v_min, v_max = np.inf, -np.inf, np.inf, -np.inf
    local, cam = np.empty(3), np.empty(3)
    for g in range(ids.shape[0]):
        i = ids[g]
        for corner in range(8):
            for a in range(3):
                sign = 1.0 if (corner >> (2 - a)) & 1 else -1.0
                local[a] = aabb[g, a] + sign * aabb[g, 3 + a]
            for c in range(3):
                cam[c] = 0.0
            for a in range(3):  # world = R_geom @ local + pos; cam = R_cam^T (world - t)
                world = geom_xpos[i, a] - T_world_cam[a, 3]
                for b in range(3):
                    world += geom_xmat[i, 3 * a + b] * local[b]
                for c in range(3):
                    cam[c] += T_world_cam[a, c] * world
            if not cam[2] > 1e-6:
                return -1, -1, -1, -1
            u = K[0, 0] * cam[0] / cam[2] + K[0, 2]
            v = K[1, 1] * cam[1] / cam[2] + K[1, 2]
            u_min, u_max = min(u_min, u), max(u_max, u)
            v_min, v_max = min(v_min, v), max(v_max, v)
    r0, r1 = max(0, int(np.floor(v_min)) - 1), min(h, int(np.floor(v_max)) + 2)
    c0, c1 = max(0, int(np.floor(u_min)) - 1), min(w, int(np.floor(u_max)) + 2)
    if r0 >= r1 or c0 >= c1:
        return 0, 0, 0, 0
    return r0, r1, c0, c1


@_jit
def pose_errors(T):
    """Of (N, 4, 4) poses: whether every entry is finite, the largest deviation of ``R R^T``
    from the identity and the smallest ``det R`` over their rotations (N = 0: True, 0, inf)."""
    finite, worst, det_min = True, 0.0, np.inf
    for n in range(T.shape[0]):
        for a in range(4):
            for b in range(4):
                finite &= np.isfinite(T[n, a, b])
        for a in range(3):
            for b in range(3):
                dot = T[n, a, 0] * T[n, b, 0] + T[n, a, 1] * T[n, b, 1] + T[n, a, 2] * T[n, b, 2]
                worst = max(worst, abs(dot - (1.0 if a == b else 0.0)))
        r = T[n]
        det = (r[0, 0] * (r[1, 1] * r[2, 2] - r[1, 2] * r[2, 1])
               - r[0, 1] * (r[1, 0] * r[2, 2] - r[1, 2] * r[2, 0])
               + r[0, 2] * (r[1, 0] * r[2, 1] - r[1, 1] * r[2, 0]))  # fmt: skip
        det_min = min(det_min, det)
    return finite, worst, det_min


@_jit
def nonzero_box(hit, r0, r1, c0, c1, bottom_up):
    """Smallest ``(r0, r1, c0, c1)`` holding every nonzero pixel of (H, W) ``hit`` inside the
    given box (image rows); ``(0, 0, 0, 0)`` if there is none.

    Each row is first tested whole (vectorised: unsigned indices spare numba's negative-index
    checks), and only its pixels left and right of the box found so far are searched, in
    blocks of 16 tested at once: pixel-by-pixel scans from both edges took 1.4 ns a pixel.
    """
    n_rows = hit.shape[0]
    t0, t1, l0, l1 = r1, r0, c1, c0
    for r in range(r0, r1):
        row = hit[n_rows - 1 - r] if bottom_up else hit[r]
        if not _any_nonzero(row, c0, c1):
            continue
        t0, t1 = min(t0, r), r + 1
        c = c0
        while c < l0:  # left of the box: its first nonzero pixel, if any
            stop = min(c + 16, l0)
            if _any_nonzero(row, c, stop):
                while row[c] == 0:
                    c += 1
                l0 = c
                break
            c = stop
        c, limit = c1, max(l1, l0)
        while c > limit:  # right of it: the last
            start = max(c - 16, limit)
            if _any_nonzero(row, start, c):
                while row[c - 1] == 0:
                    c -= 1
                l1 = c
                break
            c = start
    if t0 >= t1:
        return 0, 0, 0, 0
    return t0, t1, l0, l1


@_jit
def _any_nonzero(row, start, stop):
    seen = False
    for c in range(np.uint64(start), np.uint64(stop)):
        seen |= row[c] != 0
    return seen


@_jit
def crop_view(depth_gl, rgb_gl, cover_gl, top, left, h, w, a, b):
    """The (h, w) box at (top, left) of the read-back buffers: RGB on white (h, w, 3) uint8,
    planar depth (h, w) float32 and the mask (h, w) bool of pixels showing a geom.

    depth_gl (H, W) float32 is reversed-Z (0 at the far plane): depth = 1 / (z * a + b) with
    a and b float32 (``a = 1/near - 1/far``, ``b = 1/far``), the float32 operations numpy does.
    rgb_gl (H, 3 W) uint8 is the colour pass over black. cover_gl (H, 3 W) uint8, or None
    when nothing transparent is drawn, is 255 (1 - T) with T the transmittance of transparent
    geoms (which write no depth): adding 255 T puts them over white, and they are in the mask.
    """
    n_rows = depth_gl.shape[0]
    rgb = np.empty((h, 3 * w), np.uint8)
    depth = np.empty((h, w), np.float32)
    mask = np.empty((h, w), np.bool_)
    white_row = np.empty(3 * w, np.uint8)  # what the transparent case adds to each byte
    one = np.float32(1.0)
    for i in range(h):
        src = n_rows - 1 - (top + i)
        z, d, m = depth_gl[src, left : left + w], depth[i], mask[i]
        for j in range(w):  # branch-free, so that it vectorises
            hit = z[j] > 0
            m[j] = hit
            d[j] = (one / (z[j] * a + b)) * np.float32(hit)  # b = 1/far > 0: finite
        colour, out = rgb_gl[src, 3 * left : 3 * (left + w)], rgb[i]
        if cover_gl is None:  # numba compiles this case apart: no cost for the other
            for j in range(w):
                white = np.uint8(0) if m[j] else np.uint8(255)
                out[3 * j] = colour[3 * j] | white
                out[3 * j + 1] = colour[3 * j + 1] | white
                out[3 * j + 2] = colour[3 * j + 2] | white
        else:
            cover = cover_gl[src, 3 * left : 3 * (left + w)]  # the channels are equal
            for j in range(w):
                seen = cover[3 * j]
                white = np.uint8(0) if m[j] else np.uint8(255 - seen)
                white_row[3 * j] = white_row[3 * j + 1] = white_row[3 * j + 2] = white
                m[j] = m[j] or seen > 0  # depth stays 0 there: a Kinect sees through glass
            for q in range(3 * w):  # colour + white, saturated at 255
                total = np.uint8(colour[q] + white_row[q])
                # Written as wrap-around detection, this vectorises; min(., 255) ran 20x slower.
                out[q] = total if total >= colour[q] else np.uint8(255)
    return rgb.reshape(h, w, 3), depth, mask


@_jit
def crop_tight(depth_gl, rgb_gl, a, b):
    """:func:`nonzero_box` of a whole bottom-up read-back (no transparent geoms), then
    :func:`crop_view` of that box: (rgb, depth, mask, r0, r1, c0, c1) in its coordinates."""
    h, w = depth_gl.shape
    t0, t1, l0, l1 = nonzero_box(depth_gl, 0, h, 0, w, True)
    rgb, depth, mask = crop_view(depth_gl, rgb_gl, None, t0, l0, t1 - t0, l1 - l0, a, b)
    return rgb, depth, mask, t0, t1, l0, l1


@_jit
def depth_mm(depth_m, scale):
    """(h, w) uint16 ``depth_m * scale`` rounded half to even, as ``np.rint``: 0 stays 0.

    Only for values that fit 16 bits (the caller checks the largest); vectorised.
    """
    h, w = depth_m.shape
    mm = np.empty((h, w), np.uint16)
    magic = np.float32(2.0**23)  # (x + 2^23) - 2^23 == rint(x) for 0 <= x < 2^23, ties to even
    for i in range(h):
        row, out = depth_m[i], mm[i]
        for j in range(w):
            out[j] = np.uint16(np.int32((row[j] * scale + magic) - magic))
    return mm


@_jit
def up_filtered_band(rows, c0, fill_row, top, n_band):
    """(n_band, 1 + L) PNG scanlines with the "Up" filter through a crop whose row bytes
    (h, cb) start at byte ``c0`` of each scanline (after the filter byte), on rows of
    ``fill_row`` (L,). Where a byte and the one above are both fill, the filtered byte is 0.
    ``top`` is the crop's first image row (row 0 has zeros above it); the band ends with the
    first fill row below the crop when ``n_band > h``.
    """
    h, cb = rows.shape
    n_bytes = fill_row.shape[0]
    out = np.zeros((n_band, 1 + n_bytes), np.uint8)
    out[:, 0] = 2
    if top == 0:
        out[0, 1:] = fill_row
    fill_c = fill_row[c0 - 1 : c0 - 1 + cb]
    for i in range(n_band):
        line = out[i, c0 : c0 + cb]
        below = rows[i] if i < h else fill_c
        if i > 0:
            above = rows[i - 1]
            for j in range(cb):
                line[j] = below[j] - above[j]
        elif top == 0:
            line[:] = below
        else:
            for j in range(cb):
                line[j] = below[j] - fill_c[j]
    return out


@_jit
def bits_band(image, left, fill_row, top, n_band):
    """(n_band, 1 + L) "Up"-filtered 1-bit PNG scanlines through the (h, w) bool crop at column
    ``left``, on packed rows of ``fill_row`` (L,) (the fill's bits, the row's padding 0): as
    :func:`up_filtered_band` gives for the packed crop, in one pass. Most significant bit
    first; only the bytes that the crop touches are computed."""
    h, w = image.shape
    n_bytes = fill_row.shape[0]
    b0, b1 = left // 8, (left + w + 7) // 8
    out = np.zeros((n_band, 1 + n_bytes), np.uint8)
    out[:, 0] = 2
    if top == 0:
        out[0, 1:] = fill_row
    prev = fill_row[b0:b1].copy()  # the packed row above: fill above the crop
    cur = np.empty(b1 - b0, np.uint8)
    for i in range(n_band):
        if i < h:
            row = image[i].view(np.uint8)
            for k in range(b0, b1):
                p = 8 * k - left  # the crop column of the byte's first bit
                if 0 <= p and p + 8 <= w:  # a whole byte of crop pixels
                    cur[k - b0] = ((row[p] << 7) | (row[p + 1] << 6) | (row[p + 2] << 5)
                                   | (row[p + 3] << 4) | (row[p + 4] << 3) | (row[p + 5] << 2)
                                   | (row[p + 6] << 1) | row[p + 7])  # fmt: skip
                    continue
                byte = fill_row[k]  # an edge byte: the fill's bits where the crop is not
                for bit in range(8):
                    if 0 <= p + bit < w:
                        mask = np.uint8(0x80 >> bit)
                        byte = (byte | mask) if row[p + bit] else (byte & ~mask)
                cur[k - b0] = byte
        else:
            cur[:] = fill_row[b0:b1]  # the fill row below the crop
        line = out[i, 1 + b0 : 1 + b1]
        if i == 0 and top == 0:
            line[:] = cur  # the image's first row: zeros above it
        else:
            for k in range(b1 - b0):
                line[k] = cur[k] - prev[k]
        for k in range(b1 - b0):
            prev[k] = cur[k]
    return out


@_jit
def depth_mm_band(depth_m, scale, left, n_bytes, top, n_band):
    """The 16-bit millimetre PNG of the (h, w) float32 crop ``depth_m`` at column ``left`` of
    rows of ``n_bytes`` zero bytes, in one pass: its (n_band, 1 + n_bytes) "Up"-filtered
    scanlines (big-endian samples), the depth values (N,) at its nonzero pixels in row-major
    order, whether any value is NaN, negative or at least 65535.5 mm (its millimetres are then
    meaningless: the caller refuses the crop) and how many pixels above 0 round to 0 mm.
    Millimetres round half to even, as ``np.rint(depth_m * scale)``.
    """
    h, w = depth_m.shape
    out = np.zeros((n_band, 1 + n_bytes), np.uint8)
    out[:, 0] = 2
    values = np.empty(h * w, np.float32)
    n_values, n_below_half, bad = 0, 0, False
    magic = np.float32(2.0**23)  # (x + 2^23) - 2^23 == rint(x) for 0 <= x < 2^23, ties to even
    zero, limit = np.float32(0.0), np.float32(65535.5)  # float32: float64 would not round
    prev = np.zeros(w, np.uint16)  # zeros above the crop (its fill, and the image's top)
    cur = np.zeros(w, np.uint16)
    c0 = 1 + 2 * left
    for i in range(n_band):
        if i < h:
            row = depth_m[i]
            for j in range(w):  # branch-free, so that it vectorises
                x = row[j] * scale
                ok = (x >= 0) & (x < limit)  # NaN fails both
                bad |= not ok
                cur[j] = np.uint16(np.int32((min(max(x, zero), limit) + magic) - magic))
            # The values where the millimetres are > 0: an object's row is mostly one run
            # between background, which is copied whole (vectorised: unsigned indices spare
            # numba's negative-index checks); rows with holes go pixel by pixel.
            first, last = 0, w
            while first < w and cur[first] == 0:
                n_below_half += row[first] > 0
                first += 1
            while last > first and cur[last - 1] == 0:
                n_below_half += row[last - 1] > 0
                last -= 1
            solid = True
            for j in range(np.uint64(first), np.uint64(last)):
                solid &= cur[j] > 0
            if solid:
                start = np.uint64(n_values) - np.uint64(first)
                for j in range(np.uint64(first), np.uint64(last)):
                    values[start + j] = row[j]
                n_values += last - first
            else:
                for j in range(first, last):
                    if cur[j] > 0:
                        values[n_values] = row[j]
                        n_values += 1
                    elif row[j] > 0:
                        n_below_half += 1
        else:
            for j in range(w):
                cur[j] = 0  # the zero row below the crop
        line = out[i, c0 : c0 + 2 * w]
        for j in range(w):
            line[2 * j] = np.uint8(cur[j] >> 8) - np.uint8(prev[j] >> 8)
            line[2 * j + 1] = np.uint8(cur[j] & 0xFF) - np.uint8(prev[j] & 0xFF)
        for j in range(w):  # a loop: numba's slice assignment cost ~0.1 us a row here
            prev[j] = cur[j]
    return out, values[:n_values], bad, n_below_half  # a view: the caller copies it once


@_jit
def view_bands(rgb_rows, depth_m, mask, scale, left, width, top, n_band, rgb_fill, mask_fill):
    """The three bands of a view's crop at (top, left) in rows ``width`` pixels wide, in one
    call: :func:`up_filtered_band` of the (h, 3 w) RGB rows on ``rgb_fill``,
    :func:`depth_mm_band` of the depth (its band, values and checks) and :func:`bits_band` of
    the mask on ``mask_fill``."""
    rgb = up_filtered_band(rgb_rows, 1 + 3 * left, rgb_fill, top, n_band)
    depth, values, bad, n_below_half = depth_mm_band(depth_m, scale, left, 2 * width, top, n_band)
    bits = bits_band(mask, left, mask_fill, top, n_band)
    return rgb, depth, bits, values, bad, n_below_half


@_jit
def surface_points(mesh_vert, mesh_face, vert0, face0, n_faces, xmat, xpos, u, r1, r2):
    """(n, 3) float32 points uniform over the area of the triangles of G meshes, and the area.

    mesh_vert (V, 3) float32 and mesh_face (F, 3) int32 are the model's arrays; mesh g has
    ``n_faces[g]`` faces from ``face0[g]``, indexing vertices from ``vert0[g]``, and is placed by
    rotation ``xmat[g]`` (9,) and position ``xpos[g]`` (3,) in the frame the points are for.
    u, r1, r2 (n,) uniform in [0, 1): u picks a face by area (a binary search of the cumulative
    areas, so a face without area is never picked), r1 and r2 the barycentric point in it
    (Osada et al. 2002: s = sqrt(r1), p = (1 - s) a + s (1 - r2) b + s r2 c).
    """
    total_faces = 0
    for g in range(n_faces.shape[0]):
        total_faces += n_faces[g]
    tri = np.empty((total_faces, 3, 3))
    cdf = np.empty(total_faces)
    k, area_sum = 0, 0.0
    for g in range(n_faces.shape[0]):
        for f in range(face0[g], face0[g] + n_faces[g]):
            for corner in range(3):
                v = vert0[g] + mesh_face[f, corner]
                for a in range(3):
                    x = xpos[g, a]
                    for b in range(3):
                        x += xmat[g, 3 * a + b] * np.float64(mesh_vert[v, b])
                    tri[k, corner, a] = x
            # On scalars: slicing out the edge vectors allocated two arrays a face.
            p, q, r = tri[k, 0], tri[k, 1], tri[k, 2]
            ax, ay, az = q[0] - p[0], q[1] - p[1], q[2] - p[2]
            bx, by, bz = r[0] - p[0], r[1] - p[1], r[2] - p[2]
            cx = ay * bz - az * by
            cy = az * bx - ax * bz
            cz = ax * by - ay * bx
            area_sum += np.sqrt(cx * cx + cy * cy + cz * cz)  # twice the area: ratios count
            cdf[k] = area_sum
            k += 1
    n = u.shape[0]
    points = np.empty((n, 3), np.float32)
    if not area_sum > 0:
        return points, 0.0
    # For each sample the first face whose cumulative area exceeds u * sum, as
    # np.searchsorted(side="right"): a bisection took ~50 ns a sample (mispredicted branches).
    # Faces are found from a table of the first face at or past each of F equal steps of the
    # cumulative area, then a step or two of linear search (exact: both ways move only while
    # the comparison says so, whatever the rounding of the table).
    step_face = np.empty(total_faces + 1, np.int64)
    f = 0
    for s in range(total_faces + 1):
        level = area_sum * s / total_faces
        while f < total_faces and cdf[f] <= level:
            f += 1
        step_face[s] = f
    for i in range(n):
        target = u[i] * area_sum
        f = step_face[min(int(u[i] * total_faces), total_faces)]
        while f > 0 and cdf[f - 1] > target:
            f -= 1
        while f < total_faces and cdf[f] <= target:
            f += 1
        f = min(f, total_faces - 1)  # u * sum rounding up to the last entry
        s = np.sqrt(r1[i])
        wa, wb, wc = 1.0 - s, s * (1.0 - r2[i]), s * r2[i]
        for a in range(3):
            points[i, a] = wa * tri[f, 0, a] + wb * tri[f, 1, a] + wc * tri[f, 2, a]
    return points, 0.5 * area_sum


def signatures() -> dict[str, int]:
    """How many type signatures each kernel has compiled (a new one costs about a second)."""
    return {name: len(f.signatures) for name, f in _KERNELS.items()}


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels a datagen worker calls, for the types
    it passes, through the same calls (a test checks that rendering adds no signature). The
    single-image encoders (``encode_png``, ``encode_depth_png``) compile on first use."""
    from masslift.datagen.encode import encode_view

    gl_depth = np.zeros((4, 4), np.float32)
    gl_rgb = np.zeros((4, 4, 3), np.uint8)
    xmat, pos = np.eye(3).reshape(1, 9), np.zeros((1, 3))
    T, K = np.eye(4), np.eye(3)
    T[2, 3] = -5.0
    pose_errors(T[None])
    projected_box(pos, xmat, np.zeros(1, np.int64), np.ones((1, 6)), T, K, 4, 4)
    nonzero_box(gl_depth, 0, 4, 0, 4, True)  # the depth buffer
    nonzero_box(gl_rgb.reshape(4, 12), 0, 4, 0, 12, True)  # transparency coverage, as bytes
    nonzero_box(np.zeros((4, 4), np.bool_), 0, 4, 0, 4, False)  # a segmentation mask
    flat, a = gl_rgb.reshape(4, 12), np.float32(1.0)
    crop_view(gl_depth, flat, flat, 0, 0, 2, 2, a, a)  # with transparent geoms
    crop_tight(gl_depth, flat, a, a)
    rgb, depth, mask = crop_view(gl_depth, flat, None, 0, 0, 2, 2, a, a)
    encode_view(rgb, depth, mask, at=(1, 1), size=(4, 4))
    # The model's mesh arrays: float32 vertices, int32 faces and addresses.
    one, u = np.zeros(1, np.int32), np.full(2, 0.5)
    verts, faces = np.eye(3, dtype=np.float32), np.arange(3, dtype=np.int32).reshape(1, 3)
    surface_points(verts, faces, one, one, one + 1, xmat, pos, u, u, u)
    obj_msh.warm_up()  # the render scenes' OBJ reader


_KERNELS = {
    f.__name__: f
    for f in (
        projected_box,
        pose_errors,
        nonzero_box,
        crop_view,
        crop_tight,
        depth_mm,
        up_filtered_band,
        bits_band,
        depth_mm_band,
        view_bands,
        surface_points,
        obj_msh._parse_obj,  # the render scenes' OBJ reader
    )  # fmt: skip
}
