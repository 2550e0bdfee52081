"""Compiled hood-frame drawing: the renderer's whole per-frame path in one numba function,
pixel for pixel the frames of PIL's ImageDraw.

:class:`gazedrive.sim.hood_render.HoodRenderer` drew each frame with numpy (projection,
culling), Python (Sutherland–Hodgman clipping) and one call into PIL's C core per polygon
(about 120 a frame); the calls, the lists they take and the clipping in Python cost most of
a closed-loop step. :func:`draw_frame` does the same arithmetic in the same order, in
float64 where numpy and Python computed in float64, and fills the polygons with a port of
Pillow's scanline fill (``polygon_generic`` of ``libImaging/Draw.c``: vertices truncated to
whole sub-pixels, float32 edge slopes and crossings, its corner rule, ``roundf`` and its
``ROUND_UP`` / ``ROUND_DOWN``), so a frame is bit-identical to PIL's (tested on real
drives against the PIL path, which stays callable: ``HoodRenderer(..., raster="pil")``).

No fast-math anywhere: IEEE operations in source order are what make the frames identical.
"""

from __future__ import annotations

import math

import numba
import numpy as np

F32_HALF = np.float32(0.5)
F32_ONE = np.float32(1.0)
MAX_VERTICES = 16  # a quad clipped by 4 planes has at most 8; room to spare


@numba.njit(cache=True, inline="always")
def _roundf(v: np.float32) -> float:
    """C's roundf: half away from zero. Exact in float64 (v + 0.5 loses nothing there)."""
    d = float(v)
    if d >= 0.0:
        return math.floor(d + 0.5)
    return -math.floor(-d + 0.5)


@numba.njit(cache=True, inline="always")
def _round_up(v: np.float32) -> int:
    # Draw.c: (int)((f) >= 0.0 ? floor((f) + 0.5F) : -floor(fabs(f) + 0.5F)); the first sum
    # is a float32 one (float + float), the second a double one (fabs returns double).
    if v >= 0.0:
        return math.floor(np.float32(v + F32_HALF))
    return int(-math.floor(abs(float(v)) + 0.5))


@numba.njit(cache=True, inline="always")
def _round_down(v: np.float32) -> int:
    # Draw.c: (int)((f) >= 0.0 ? ceil((f) - 0.5F) : -ceil(fabs(f) - 0.5F)).
    if v >= 0.0:
        return math.ceil(np.float32(v - F32_HALF))
    return int(-math.ceil(abs(float(v)) - 0.5))


@numba.njit(cache=True, inline="always")
def _hline(image: np.ndarray, x0: int, y: int, x1: int, ink: np.uint32) -> None:
    """Draw.c's hline32: one row from x0 to x1 inclusive, clipped to the image (H, W)
    uint32, one RGBX pixel per element as PIL stores RGB."""
    height, width = image.shape[0], image.shape[1]
    if y < 0 or y >= height:
        return
    if x0 < 0:
        x0 = 0
    elif x0 >= width:
        return
    if x1 < 0:
        return
    elif x1 >= width:
        x1 = width - 1
    line = image[y]
    for x in range(x0, x1 + 1):
        line[x] = ink


@numba.njit(cache=True)
def fill_polygon(
    image: np.ndarray,
    xy: np.ndarray,
    count: int,
    ink: np.uint32,
    edge: np.ndarray,
    e_dx: np.ndarray,
    table: np.ndarray,
    xx: np.ndarray,
) -> None:
    """``ImagingDrawPolygon(fill=1)`` on an RGB image held as (H, W) uint32: ``xy``
    (count, 2) int64 vertices (already truncated as PIL truncates its float coordinates).
    ``edge`` (6, ≥ count) int64, ``e_dx`` (≥ count) float32, ``table`` (≥ count) int64 and
    ``xx`` (≥ 2·count) float32 are scratch space, reused from polygon to polygon."""
    if count <= 0:
        return
    # Edge list (Draw.c add_edge), merging a horizontal edge that continues another one.
    e_x0, e_y0, e_xmin, e_xmax, e_ymin, e_ymax = (
        edge[0],
        edge[1],
        edge[2],
        edge[3],
        edge[4],
        edge[5],
    )
    n = 0
    i = 0
    while i < count - 1:
        x0, y0, x1, y1 = xy[i, 0], xy[i, 1], xy[i + 1, 0], xy[i + 1, 1]
        merged = False
        if y0 == y1 and i != 0 and y0 == xy[i - 1, 1]:
            if x1 > x0 and x0 > xy[i - 1, 0]:
                e_xmax[n - 1] = x1
                merged = True
            elif x1 < x0 and x0 < xy[i - 1, 0]:
                e_xmin[n - 1] = x1
                merged = True
        if not merged:
            _add_edge(e_x0, e_y0, e_xmin, e_xmax, e_ymin, e_ymax, e_dx, n, x0, y0, x1, y1)
            n += 1
        i += 1
    if xy[i, 0] != xy[0, 0] or xy[i, 1] != xy[0, 1]:
        _add_edge(
            e_x0,
            e_y0,
            e_xmin,
            e_xmax,
            e_ymin,
            e_ymax,
            e_dx,
            n,
            xy[i, 0],
            xy[i, 1],
            xy[0, 0],
            xy[0, 1],
        )
        n += 1
    if n <= 0:
        return

    # polygon_generic, eofill 0, no mask, no alpha.
    height = image.shape[0]
    ymin = height - 1
    ymax = 0
    edges = 0
    for k in range(n):
        if ymin > e_ymin[k]:
            ymin = e_ymin[k]
        if ymax < e_ymax[k]:
            ymax = e_ymax[k]
        if e_ymin[k] == e_ymax[k]:
            _hline(image, e_xmin[k], e_ymin[k], e_xmax[k], ink)
            continue
        table[edges] = k
        edges += 1
    if ymin < 0:
        ymin = 0
    if ymax > height:
        ymax = height
    y = ymin
    while y <= ymax:
        j = 0
        for t in range(edges):
            c = table[t]
            if y >= e_ymin[c] and y <= e_ymax[c]:
                xx[j] = np.float32(y - e_y0[c]) * e_dx[c] + np.float32(e_x0[c])
                j += 1
                if y == e_ymax[c] and y < ymax:
                    xx[j] = xx[j - 1]  # "needed to draw consistent polygons"
                    j += 1
                elif (y == e_ymin[c] or y == e_ymax[c]) and e_dx[c] != 0:
                    # Connect discontiguous corners.
                    for q in range(t):
                        o = table[q]
                        if (y != e_ymin[o] and y != e_ymax[o]) or e_dx[o] == 0:
                            continue
                        other_x = np.float32(y - e_y0[o]) * e_dx[o] + np.float32(e_x0[o])
                        if _roundf(xx[j - 1]) == _roundf(other_x):
                            offset = -1 if y == e_ymax[c] else 1
                            adjacent = np.float32(y + offset - e_y0[c]) * e_dx[c] + np.float32(
                                e_x0[c]
                            )
                            if y + offset >= e_ymin[o] and y + offset <= e_ymax[o]:
                                adjacent_other = np.float32(y + offset - e_y0[o]) * e_dx[
                                    o
                                ] + np.float32(e_x0[o])
                                if xx[j - 1] > np.float32(adjacent + F32_ONE) and xx[
                                    j - 1
                                ] > np.float32(adjacent_other + F32_ONE):
                                    xx[j - 1] = np.float32(
                                        _roundf(max(adjacent, adjacent_other)) + 1.0
                                    )
                                elif xx[j - 1] < np.float32(adjacent - F32_ONE) and xx[
                                    j - 1
                                ] < np.float32(adjacent_other - F32_ONE):
                                    xx[j - 1] = np.float32(
                                        _roundf(min(adjacent, adjacent_other)) - 1.0
                                    )
                                break
        # qsort by value: equal values are interchangeable, so any sort gives the same row.
        for a in range(1, j):
            v = xx[a]
            p = a - 1
            while p >= 0 and xx[p] > v:
                xx[p + 1] = xx[p]
                p -= 1
            xx[p + 1] = v
        for a in range(1, j, 2):
            _hline(image, _round_up(xx[a - 1]), y, _round_down(xx[a]), ink)
        y += 1


@numba.njit(cache=True, inline="always")
def _add_edge(e_x0, e_y0, e_xmin, e_xmax, e_ymin, e_ymax, e_dx, n, x0, y0, x1, y1) -> None:
    if x0 <= x1:
        e_xmin[n], e_xmax[n] = x0, x1
    else:
        e_xmin[n], e_xmax[n] = x1, x0
    if y0 <= y1:
        e_ymin[n], e_ymax[n] = y0, y1
    else:
        e_ymin[n], e_ymax[n] = y1, y0
    if y0 == y1:
        e_dx[n] = np.float32(0.0)
    else:
        e_dx[n] = np.float32(np.float32(x1 - x0) / np.float32(y1 - y0))
    e_x0[n], e_y0[n] = x0, y0


@numba.njit(cache=True)
def draw_frame(
    quads: np.ndarray,
    colors: np.ndarray,
    background: np.ndarray,
    image: np.ndarray,
    frame: np.ndarray,
    pose: np.ndarray,
    lens: np.ndarray,
    planes: np.ndarray,
    supersample: int,
) -> None:
    """Draw one hood frame into ``frame`` (H, W, 3) uint8, ``image`` (H·s, W·s) uint32 being
    the supersampled canvas (RGBX bytes, as PIL holds an RGB image) and ``background`` its
    sky/ground fill (the same shape and type).

    ``quads`` (N, 4, 2) world quads in drawing order, ``colors`` (N,) uint32 their RGBX fills;
    ``pose`` = (eye x, eye y, sin heading, cos heading); ``lens`` = (eye height, sin pitch,
    cos pitch, near, far, k_side, k_bottom, focal px, cx, cy); ``planes`` (4, 4) the
    clipping planes a·v ≥ d. Every expression follows ``HoodCamera.to_camera``,
    ``HoodRenderer._draw_polygons`` and ``hood_render._clip`` term for term.
    """
    image[:] = background
    ex, ey, sh, ch = pose[0], pose[1], pose[2], pose[3]
    h, sp, cp, near, far = lens[0], lens[1], lens[2], lens[3], lens[4]
    k_side, k_bottom, f, cx, cy = lens[5], lens[6], lens[7], lens[8], lens[9]
    s = float(supersample)
    cam = np.empty((4, 3))
    poly = np.empty((MAX_VERTICES, 3))
    clipped = np.empty((MAX_VERTICES, 3))
    side = np.empty(MAX_VERTICES)
    xy = np.empty((MAX_VERTICES, 2), np.int64)
    edge = np.empty((6, MAX_VERTICES), np.int64)
    e_dx = np.empty(MAX_VERTICES, np.float32)
    table = np.empty(MAX_VERTICES, np.int64)
    xx = np.empty(2 * MAX_VERTICES, np.float32)
    for q in range(quads.shape[0]):
        all_behind = all_right = all_left = all_below = True
        inside = True
        zmin = np.inf
        for v in range(4):
            rel0 = quads[q, v, 0] - ex
            rel1 = quads[q, v, 1] - ey
            ahead = -rel0 * sh + rel1 * ch
            right = rel0 * ch + rel1 * sh
            x = right
            y = h * cp - ahead * sp
            z = ahead * cp + h * sp
            cam[v, 0], cam[v, 1], cam[v, 2] = x, y, z
            ks, kb = k_side * z, k_bottom * z
            all_behind &= z < near
            all_right &= x > ks
            all_left &= x < -ks
            all_below &= y > kb
            zmin = min(zmin, z)
            inside &= z >= near and abs(x) <= ks and y <= kb
        if all_behind or all_right or all_left or all_below or zmin > far:
            continue
        ink = colors[q]
        if inside:
            for v in range(4):
                zk = max(cam[v, 2], near)
                xy[v, 0] = int((cx + f * cam[v, 0] / zk) * s)
                xy[v, 1] = int((cy + f * cam[v, 1] / zk) * s)
            fill_polygon(image, xy, 4, ink, edge, e_dx, table, xx)
            continue
        count = 4
        poly[:4] = cam
        for p in range(planes.shape[0]):
            if count == 0:
                break
            a, bb, c, d = planes[p, 0], planes[p, 1], planes[p, 2], planes[p, 3]
            lowest = np.inf
            for v in range(count):
                side[v] = a * poly[v, 0] + bb * poly[v, 1] + c * poly[v, 2] - d
                lowest = min(lowest, side[v])
            if lowest >= 0:
                continue
            out = 0
            px, py, pz = poly[count - 1, 0], poly[count - 1, 1], poly[count - 1, 2]
            prev_in = side[count - 1]
            for v in range(count):
                qx, qy, qz = poly[v, 0], poly[v, 1], poly[v, 2]
                cur_in = side[v]
                if (cur_in >= 0) != (prev_in >= 0):
                    t = prev_in / (prev_in - cur_in)
                    clipped[out, 0] = px + t * (qx - px)
                    clipped[out, 1] = py + t * (qy - py)
                    clipped[out, 2] = pz + t * (qz - pz)
                    out += 1
                if cur_in >= 0:
                    clipped[out, 0], clipped[out, 1], clipped[out, 2] = qx, qy, qz
                    out += 1
                px, py, pz, prev_in = qx, qy, qz, cur_in
            poly[:out] = clipped[:out]
            count = out
        if count >= 3:
            for v in range(count):
                xy[v, 0] = int((cx + f * poly[v, 0] / poly[v, 2]) * s)
                xy[v, 1] = int((cy + f * poly[v, 1] / poly[v, 2]) * s)
            fill_polygon(image, xy, count, ink, edge, e_dx, table, xx)
    reduce_blocks(image, frame, supersample)


@numba.njit(cache=True)
def reduce_blocks(image: np.ndarray, frame: np.ndarray, s: int) -> None:
    """``frame`` (H, W, 3) = the rounded mean of each s × s block of ``image`` (H·s, W·s)
    uint32 RGBX, (sum + s²/2) // s² per channel: what ``Image.reduce`` gives where it is
    exact, and what the PIL path's numpy sums give elsewhere.

    The channels are summed two at a time in 16-bit lanes of a uint32 (R and B, G and X):
    a lane holds up to 65535 ≥ 255 · s² for s ≤ 16."""
    height, width = frame.shape[0], frame.shape[1]
    area = s * s
    half = area // 2
    wide = image.shape[1]
    even = np.empty(wide, np.uint32)  # per canvas column, summed down the block's rows: R, B
    odd = np.empty(wide, np.uint32)  # G, X
    mask, low = np.uint32(0x00FF00FF), np.uint32(0xFFFF)
    shift = np.uint32(0)  # a power-of-two area divides by a shift, ~10× cheaper
    while np.uint32(1) << shift < area:
        shift += np.uint32(1)
    if np.uint32(1) << shift != area:
        shift = np.uint32(99)  # not a power of two: divide
    for row in range(height):
        even[:] = 0
        odd[:] = 0
        for i in range(s):
            line = image[row * s + i]
            for x in range(wide):
                v = line[x]
                even[x] += v & mask
                odd[x] += (v >> np.uint32(8)) & mask
        for col in range(width):
            rb = np.uint32(0)
            gx = np.uint32(0)
            for k in range(s):
                rb += even[col * s + k]
                gx += odd[col * s + k]
            r, g, b = (rb & low) + half, (gx & low) + half, (rb >> np.uint32(16)) + half
            if shift != 99:
                frame[row, col, 0], frame[row, col, 1] = r >> shift, g >> shift
                frame[row, col, 2] = b >> shift
            else:
                frame[row, col, 0], frame[row, col, 1], frame[row, col, 2] = (
                    r // area,
                    g // area,
                    b // area,
                )
