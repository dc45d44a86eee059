"""SUSAN's compiled kernels: the reference program's loops (susan2l.c), one pixel at a time.

:mod:`dac_ros.susan_response` calls them on candidate pixels it has checked: every index
argument is documented with the border it needs. The vector kernel, 64 pixels at a time, is
:mod:`dac_ros.kernels.usan_vector`; it gives the same maps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .usan_vector import LANES, lowest_set_bit

#: The 37-pixel circular mask: offsets (dx, dy) with dx**2 + dy**2 <= 11, raster order,
#: nucleus (0, 0) included.
MASK_OFFSETS = np.array(
    [(dx, dy) for dy in range(-3, 4) for dx in range(-3, 4) if dx * dx + dy * dy <= 11],
    dtype=np.int64,
)
RING = MASK_OFFSETS[np.any(MASK_OFFSETS != 0, axis=1)]  # the 36 non-nucleus offsets


@njit(cache=True, nogil=True)
def usan_moments(gray, lut, rows, cols):  # pragma: no cover
    """(K, 3) int32: each point's USAN area n (nucleus included) and centroid moments
    ``sum c dx``, ``sum c dy`` over the ring. Points lie 3 px inside the image (checked by
    :func:`usan_moments_at`).
    """
    out = np.empty((rows.shape[0], 3), np.int32)
    for q in range(rows.shape[0]):
        r, c0 = rows[q], cols[q]
        nucleus = np.int32(gray[r, c0])
        n = 100
        x = 0
        y = 0
        for k in range(RING.shape[0]):
            dx, dy = RING[k, 0], RING[k, 1]
            c = np.int32(lut[abs(np.int32(gray[r + dy, c0 + dx]) - nucleus)])
            n += c
            x += c * dx
            y += c * dy
        out[q, 0] = n
        out[q, 1] = x
        out[q, 2] = y
    return out


@njit(cache=True, nogil=True)
def corner_responses(flat, lut, g, candidates, offsets, width, full):  # pragma: no cover
    """Reference susan_corners / susan_corners_quick on the candidate pixels; returns R per pixel.

    n sums c over the 36 ring pixels (``offsets``, :data:`RING` order, plus 100 for the
    nucleus), stopping once n >= g as the reference does. Full mode: centroid x = sum c dx,
    y = sum c dy must satisfy x^2 + y^2 > n^2 / 2 (integer division), and the three pixels
    stepped from the nucleus towards the centroid (dominant axis, the other coordinate rounded
    half away from zero from k * minor / |major|) must have sum c > 290.

    Indices: ``candidates`` lie at least ``border`` (5 full, 7 quick) px from every edge
    (:func:`corner_response`, :func:`~dac_ros.susan.features_at`); the ring, the centroid
    rows and the three stepped pixels (|minor| <= |major| <= 3) reach at most 3 px from the
    nucleus.
    """
    out = np.zeros(candidates.shape[0], np.int32)
    for q in range(candidates.shape[0]):
        p = candidates[q]
        nucleus = np.int32(flat[p])
        n = 100
        # c >= 0, so testing n >= g after each block of 9 decides as the reference's test
        # after each pixel does, with a quarter of the branches.
        for start in range(0, 36, 9):
            for k in range(start, start + 9):
                n += np.int32(lut[abs(np.int32(flat[p + offsets[k]]) - nucleus)])
            if n >= g:
                break
        if n >= g:
            continue
        if full:
            # The centroid row by row over the 37-pixel mask (half widths 1, 2, 3, 3, 3, 2, 1;
            # the nucleus adds nothing): y from the row sums, x from the columns.
            x = 0
            y = 0
            for row in range(-3, 4):
                half = 3 - max(abs(row) - 1, 0)
                base = p + row * width
                row_sum = 0
                for col in range(-half, half + 1):
                    c = np.int32(lut[abs(np.int32(flat[base + col]) - nucleus)])
                    row_sum += c
                    x += c * col
                y += row * row_sum
            if x * x + y * y <= (n * n) // 2:
                continue
            if towards_centroid(flat, lut, p, x, y, width) <= 290:
                continue
        out[q] = g - n
    return out


@njit(cache=True, nogil=True, inline="always")
def towards_centroid(flat, lut, p, x, y, width):  # pragma: no cover
    """Sum of c over the three pixels stepped from nucleus ``p`` towards the centroid
    moments (x, y): k = 1, 2, 3 px along the dominant axis (x's when ``y^2 < x^2``), the other
    coordinate ``k * minor / |major|`` (float32) rounded half away from zero, so at most 3 px
    from p. Written without branches on the data (they mispredict).
    """
    along_x = y * y < x * x
    major = x if along_x else y
    minor_moment = y if along_x else x
    major_stride = 1 if along_x else width
    minor_stride = width if along_x else 1
    slope = np.float32(minor_moment) / np.float32(abs(major))
    step = major_stride if major > 0 else -major_stride
    nucleus = np.int32(flat[p])
    total = 0
    for k in range(1, 4):
        v = np.float32(k) * slope
        minor = int(v + (-0.5 if v < 0 else 0.5))  # in float64, as the reference
        total += np.int32(lut[abs(np.int32(flat[p + minor * minor_stride + k * step]) - nucleus)])
    return total


@njit(cache=True, nogil=True)
def corner_points(
    gray, lut, response, moment_x, moment_y, masks, y0, y1, x0, x1, full, points
):  # pragma: no cover
    """The vector kernel's corners in the band, from its masks: in full mode the test towards
    the centroid (failures get response 0), then the flat indices of the corners left,
    appended to ``points`` in raster order; returns their count. The band lies 5 px inside
    the image in full mode (the steps reach 3 px). The last vector of a row overlaps the one
    before: its lanes already seen are skipped.
    """
    width = gray.shape[1]
    flat = gray.ravel()
    values = response.ravel()
    xs = moment_x.ravel()
    ys = moment_y.ravel()
    chunks = (x1 - x0 + LANES - 1) // LANES
    count = 0
    for row in range(y0, y1):
        for chunk in range(chunks):
            first = x0 + chunk * LANES
            start = min(first, x1 - LANES)
            bits = masks[row, chunk] >> np.uint64(first - start)  # lanes seen before: gone
            while bits:
                p = row * width + first + lowest_set_bit(bits)
                bits &= bits - np.uint64(1)
                if (
                    full
                    and towards_centroid(flat, lut, p, np.int32(xs[p]), np.int32(ys[p]), width)
                    <= 290
                ):
                    values[p] = 0
                    continue
                points[count] = p
                count += 1
    return count


@njit(cache=True, nogil=True)
def areas_below(flat, lut, g, candidates, offsets):  # pragma: no cover
    """USAN area n at each candidate, stopping once it exceeds g (then any value > g).
    Candidates lie at least 3 px from every edge, the ring's reach.
    """
    out = np.empty(candidates.shape[0], np.int32)
    for q in range(candidates.shape[0]):
        p = candidates[q]
        nucleus = np.int32(flat[p])
        n = 100
        for k in range(offsets.shape[0]):
            n += np.int32(lut[abs(np.int32(flat[p + offsets[k]]) - nucleus)])
            if n > g:
                break
        out[q] = n
    return out


@njit(cache=True, nogil=True)
def local_maxima(response, candidates, dx, dy, strict):  # pragma: no cover
    """(N, 2) int64 positions (x, y) of the ``candidates`` (flat indices, raster order) that
    beat each neighbour (``>`` where strict, else ``>=``); neighbours outside the map count
    as 0.
    """
    h, w = response.shape
    flat = response.ravel()
    peaks = np.empty((candidates.shape[0], 2), np.int64)
    count = 0
    for p in candidates:
        r, c = p // w, p % w
        centre = flat[p]
        keep = True
        for k in range(dx.shape[0]):
            rr, cc = r + dy[k], c + dx[k]
            if rr < 0 or rr >= h or cc < 0 or cc >= w:
                continue
            other = flat[rr * w + cc]
            if (strict[k] and not centre > other) or (not strict[k] and not centre >= other):
                keep = False
                break
        if keep:
            peaks[count, 0] = c
            peaks[count, 1] = r
            count += 1
    return peaks[:count].copy()


# susan_thin's weights for extending a line end: with the existing neighbour at 3x3 position p
# (raster order), row p multiplies the candidate responses: 0 on that neighbour's side,
# 2 next to it, 3 further round, 4 straight opposite.
AWAY_FROM = np.array(
    [
        [0, 0, 2, 0, 1, 3, 2, 3, 4],
        [0, 0, 0, 2, 1, 2, 3, 4, 3],
        [2, 0, 0, 3, 1, 0, 4, 3, 2],
        [0, 2, 3, 0, 1, 4, 0, 2, 3],
        [1, 1, 1, 1, 1, 1, 1, 1, 1],  # (the centre: never the neighbour)
        [3, 2, 0, 4, 1, 0, 3, 2, 0],
        [2, 3, 4, 0, 1, 3, 0, 0, 2],
        [3, 4, 3, 2, 1, 2, 0, 0, 0],
        [4, 3, 2, 3, 1, 0, 2, 0, 0],
    ],
    np.float64,
)


@njit(cache=True, nogil=True)
def thin_edges(r, mid):  # pragma: no cover
    """Smith's susan_thin: one raster pass over the edge map ``mid`` (< 8 = edgel), in place.

    Isolated points are removed; line ends (one neighbour) may be extended by up to a few
    pixels towards the strongest response opposite the neighbour (mid codes 3..7 count the
    extensions); points with two neighbours are moved back into line or removed at odd
    right angles; points with more neighbours are removed when that does not break the
    line. After a change the scan jumps back so the neighbourhood is revisited.

    Indices: the scan covers rows and columns 4 .. size - 5 (jumps back clamp at 4) and reads
    and writes at most 2 px from the scanned pixel.
    """
    h, w = mid.shape
    i = 4
    while i < h - 4:
        j = 4
        while j < w - 4:
            if mid[i, j] < 8:
                centre = r[i, j]
                n = 0
                for di in range(-1, 2):
                    for dj in range(-1, 2):
                        if (di != 0 or dj != 0) and mid[i + di, j + dj] < 8:
                            n += 1
                if n == 0:
                    mid[i, j] = 100
                if n == 1 and mid[i, j] < 6:
                    # Strongest neighbour, weighted away from the one already present.
                    weight = np.zeros(9)
                    k = 0
                    for di in range(-1, 2):
                        for dj in range(-1, 2):
                            weight[k] = 0.0 if k == 4 else r[i + di, j + dj]
                            k += 1
                    present = 0
                    for k in range(9):
                        if k != 4 and mid[i + k // 3 - 1, j + k % 3 - 1] < 8:
                            present = k
                            break
                    for k in range(9):
                        weight[k] *= AWAY_FROM[present, k]
                    best, a, b = 0.0, 0, 0
                    for y in range(3):
                        for x in range(3):
                            if weight[3 * y + x] > best:
                                best, a, b = weight[3 * y + x], y, x
                    if best > 0:
                        if mid[i, j] < 4:
                            mid[i + a - 1, j + b - 1] = 4
                        else:
                            mid[i + a - 1, j + b - 1] = mid[i, j] + 1
                        if 2 * a + b < 3:  # the new point lies behind the scan: go back
                            i = max(i + a - 1, 4)
                            j = max(j + b - 2, 4)
                elif n == 2:
                    b00 = int(mid[i - 1, j - 1] < 8)
                    b02 = int(mid[i - 1, j + 1] < 8)
                    b20 = int(mid[i + 1, j - 1] < 8)
                    b22 = int(mid[i + 1, j + 1] < 8)
                    if (b00 + b02 + b20 + b22) == 2 and ((b00 or b22) and (b02 or b20)):
                        # Two diagonal neighbours on one side: move the point back into line.
                        if b00:
                            x, y = (0, -1) if b02 else (-1, 0)
                        else:
                            x, y = (1, 0) if b02 else (0, 1)
                        if (
                            centre > 0
                            and r[i + y, j + x] / centre > 0.7
                            and (
                                (
                                    x == 0
                                    and mid[i + 2 * y, j] > 7
                                    and mid[i + 2 * y, j - 1] > 7
                                    and mid[i + 2 * y, j + 1] > 7
                                )
                                or (
                                    y == 0
                                    and mid[i, j + 2 * x] > 7
                                    and mid[i + 1, j + 2 * x] > 7
                                    and mid[i - 1, j + 2 * x] > 7
                                )
                            )
                        ):
                            mid[i, j] = 100
                            mid[i + y, j + x] = 3
                    else:
                        b01 = int(mid[i - 1, j] < 8)
                        b12 = int(mid[i, j + 1] < 8)
                        b21 = int(mid[i + 1, j] < 8)
                        b10 = int(mid[i, j - 1] < 8)
                        if (
                            (b01 + b12 + b21 + b10) == 2
                            and ((b10 or b12) and (b01 or b21))
                            and (
                                (b01 and (mid[i - 2, j - 1] < 8 or mid[i - 2, j + 1] < 8))
                                or (b10 and (mid[i - 1, j - 2] < 8 or mid[i + 1, j - 2] < 8))
                                or (b12 and (mid[i - 1, j + 2] < 8 or mid[i + 1, j + 2] < 8))
                                or (b21 and (mid[i + 2, j - 1] < 8 or mid[i + 2, j + 1] < 8))
                            )
                        ):
                            # An odd right angle: drop its corner point.
                            mid[i, j] = 100
                            i = max(i - 1, 4)
                            j = max(j - 2, 4)
                elif n > 2:
                    b01 = int(mid[i - 1, j] < 8)
                    b12 = int(mid[i, j + 1] < 8)
                    b21 = int(mid[i + 1, j] < 8)
                    b10 = int(mid[i, j - 1] < 8)
                    if (b01 + b12 + b21 + b10) > 1:
                        p1 = int(mid[i - 1, j - 1] < 8) | b01
                        p2 = int(mid[i - 1, j + 1] < 8) | b12
                        p3 = int(mid[i + 1, j + 1] < 8) | b21
                        p4 = int(mid[i + 1, j - 1] < 8) | b10
                        crossings = (p1 + p2 + p3 + p4) - (
                            (b01 and p2) + (b12 and p3) + (b21 and p4) + (b10 and p1)
                        )
                        if crossings < 2:  # removing it keeps the line connected
                            mid[i, j] = 100
                            i = max(i - 1, 4)
                            j = max(j - 2, 4)
            j += 1
        i += 1


@njit(cache=True, nogil=True, inline="always")
def _clear_of_binned(x, y, cx, cy, nx, ny, head, following, points, limit2):  # pragma: no cover
    """Whether no point binned in the 3 x 3 cells around cell (cx, cy) of an nx x ny grid
    (``head``: each cell's last point, ``following``: the point binned before it in its cell,
    -1 ends) lies closer than ``sqrt(limit2)`` px to (x, y).
    """
    for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
        for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
            other = head[gy * nx + gx]
            while other >= 0:
                dx, dy = x - points[other, 0], y - points[other, 1]
                if dx * dx + dy * dy < limit2:
                    return False
                other = following[other]
    return True


@njit(cache=True, nogil=True)
def spaced(points, order, min_distance, limit):  # pragma: no cover
    """The greedy spacing of _select: ``order`` filtered, stopping at ``limit`` kept (-1: all).
    ``points`` are pixel positions (>= 0): the grid spans 0 .. their maximum, so every
    point's cell exists (cell indices are clamped all the same).
    """
    size = max(min_distance, 1.0)
    nx = max(int(points[:, 0].max() / size) + 1, 1)
    ny = max(int(points[:, 1].max() / size) + 1, 1)
    head = np.full(nx * ny, -1, np.int64)
    following = np.full(points.shape[0], -1, np.int64)
    kept = np.empty(order.shape[0], np.int64)
    count = 0
    limit2 = min_distance * min_distance
    for index in order:
        x, y = points[index, 0], points[index, 1]
        cx = min(max(int(x / size), 0), nx - 1)
        cy = min(max(int(y / size), 0), ny - 1)
        if not _clear_of_binned(x, y, cx, cy, nx, ny, head, following, points, limit2):
            continue
        kept[count] = index
        count += 1
        if count == limit:
            break
        cell = cy * nx + cx
        following[index] = head[cell]
        head[cell] = index
    return kept[:count]


@njit(cache=True, nogil=True)
def spaced_after(points, fixed, min_distance):  # pragma: no cover
    """Indices (ascending, all >= ``fixed``) of the rows of ``points`` (N, 2) float64 kept
    when the first ``fixed`` rows are placed and each later row, in order, is kept only if at
    least ``min_distance`` px (Euclidean) from every row placed or kept before it.
    Kept points are binned in cells of side ``min_distance`` spanning the points' extent, so
    each test reads the 3 x 3 cells around the point.
    """
    n = points.shape[0]
    kept = np.empty(max(n - fixed, 0), np.int64)
    if n == 0:
        return kept
    size = max(min_distance, 1.0)
    x0, y0 = points[:, 0].min(), points[:, 1].min()
    nx = int((points[:, 0].max() - x0) / size) + 1
    ny = int((points[:, 1].max() - y0) / size) + 1
    head = np.full(nx * ny, -1, np.int64)
    following = np.full(n, -1, np.int64)
    count = 0
    limit2 = min_distance * min_distance
    for index in range(n):
        x, y = points[index, 0], points[index, 1]
        cx = min(max(int((x - x0) / size), 0), nx - 1)
        cy = min(max(int((y - y0) / size), 0), ny - 1)
        if index >= fixed:
            if not _clear_of_binned(x, y, cx, cy, nx, ny, head, following, points, limit2):
                continue
            kept[count] = index
            count += 1
        cell = cy * nx + cx
        following[index] = head[cell]
        head[cell] = index
    return kept[:count]


@njit(cache=True, nogil=True)
def near_any(points, others, distance):  # pragma: no cover
    """(N,) bool: which rows of ``points`` (N, 2) float64 lie closer than ``distance`` px
    (Euclidean) to a row of ``others`` (M, 2) float64; ``others`` are binned in cells of side
    ``distance``, so each test reads the 3 x 3 cells around the point.
    """
    n, m = points.shape[0], others.shape[0]
    near = np.zeros(n, np.bool_)
    if n == 0 or m == 0:
        return near
    size = max(distance, 1.0)
    x0, y0 = others[:, 0].min(), others[:, 1].min()
    nx = int((others[:, 0].max() - x0) / size) + 1
    ny = int((others[:, 1].max() - y0) / size) + 1
    head = np.full(nx * ny, -1, np.int64)
    following = np.full(m, -1, np.int64)
    for index in range(m):
        cx = min(max(int((others[index, 0] - x0) / size), 0), nx - 1)
        cy = min(max(int((others[index, 1] - y0) / size), 0), ny - 1)
        following[index] = head[cy * nx + cx]
        head[cy * nx + cx] = index
    limit2 = distance * distance
    for q in range(n):
        x, y = points[q, 0], points[q, 1]
        fx, fy = np.floor((x - x0) / size), np.floor((y - y0) / size)
        if fx < -1 or fy < -1 or fx > nx or fy > ny:
            continue  # more than a cell away from every other point
        cx, cy = min(max(int(fx), 0), nx - 1), min(max(int(fy), 0), ny - 1)
        near[q] = not _clear_of_binned(x, y, cx, cy, nx, ny, head, following, others, limit2)
    return near


@njit(cache=True, nogil=True)
def corner_features(response, moment_x, moment_y, g, cols, rows, subpixel):  # pragma: no cover
    """Each corner's position, response, USAN area and centroid offset, read from a corner
    map whose response is ``g - n`` (n > 0) at the (K,) pixel ``cols``, ``rows`` and its
    moment maps ``sum c dx``, ``sum c dy``.

    Returns (K, 2) float32 positions (x, y), shifted with ``subpixel`` by the parabola's peak
    along each axis (``d = (R(-1) - R(+1)) / (2 (R(-1) - 2 R(0) + R(+1)))`` where the
    curvature is negative, clipped to [-0.5, 0.5]; neighbours outside the map read as the
    edge pixel), (K,) float32 responses, (K,) float32 areas n / 100 and (K, 2) float32
    centroid offsets ``(sum c dx, sum c dy) / n``; all in float64 before the cast, as NumPy.
    """
    h, w = response.shape
    count = cols.shape[0]
    xy = np.empty((count, 2), np.float32)
    values = np.empty(count, np.float32)
    areas = np.empty(count, np.float32)
    centroids = np.empty((count, 2), np.float32)
    for q in range(count):
        x, y = cols[q], rows[q]
        centre = np.float64(response[y, x])
        n = np.float64(np.int64(g) - np.int64(response[y, x]))
        values[q] = np.float32(response[y, x])
        areas[q] = np.float32(n / 100.0)
        centroids[q, 0] = np.float32(np.float64(moment_x[y, x]) / n)
        centroids[q, 1] = np.float32(np.float64(moment_y[y, x]) / n)
        shift_x = 0.0
        shift_y = 0.0
        if subpixel:
            for axis in range(2):
                if axis == 0:
                    left = np.float64(response[y, max(x - 1, 0)])
                    right = np.float64(response[y, min(x + 1, w - 1)])
                else:
                    left = np.float64(response[max(y - 1, 0), x])
                    right = np.float64(response[min(y + 1, h - 1), x])
                curvature = left - 2 * centre + right
                shift = 0.0
                if curvature < 0:
                    shift = min(max(0.5 * (left - right) / curvature, -0.5), 0.5)
                if axis == 0:
                    shift_x = shift
                else:
                    shift_y = shift
        xy[q, 0] = np.float32(np.float64(x) + shift_x)
        xy[q, 1] = np.float32(np.float64(y) + shift_y)
    return xy, values, areas, centroids
