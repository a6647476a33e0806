"""Shi-Tomasi corners computed as ``cv2.goodFeaturesToTrack`` computes them, in numba (paper III.A).

OpenCV builds the minimum-eigenvalue image in five passes over the whole frame (two Sobel
filters, the gradient products, a box filter of a 3-channel float image, the eigenvalues), then
sorts every local maximum above the quality threshold. Here the same arithmetic runs row by row
in one kernel, and only the candidates are sorted. The results are bit-identical to OpenCV's:
the Sobel filters use the same fused multiply-adds, the box sums the same float64 running sums
(``tests/core/test_gftt.py`` compares every eigenvalue and every corner with cv2). Only
``block_size`` 3 (the default) has this path; other block sizes call OpenCV.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

__all__ = ["good_features", "min_eigen_image"]

# Smallest frame the kernel handles (reflected borders need 2 pixels; tiny frames use OpenCV).
_MIN_SIZE = 4
_BLOCK = 16


@intrinsic
def _fma(typingctx, a, b, c):
    # float32 fused multiply-add, as OpenCV's vectorised filters use (v_fma).
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _reflect(i, n):
    # BORDER_REFLECT_101 for one pixel beyond either edge.
    if i < 0:
        return 1
    if i >= n:
        return n - 2
    return i


@numba.njit(cache=True, nogil=True, inline="always")
def _smooth_fma(left, mid, right, k1, k2):
    return _fma(right, k1, _fma(mid, k2, left * k1))


@numba.njit(cache=True, nogil=True, inline="always")
def _smooth_plain(left, mid, right, k1, k2):
    return (left * k1 + mid * k2) + right * k1


@numba.njit(cache=True, nogil=True, inline="always")
def _gradients(up, mid, dn, xl, x, xr, fused, k1, k2, dx, dy):
    # dx: [-1 0 1] along the row (exact), then [k1 2k1 k1] down the column
    r_up = np.float32(up[xr]) - np.float32(up[xl])
    r_mid = np.float32(mid[xr]) - np.float32(mid[xl])
    r_dn = np.float32(dn[xr]) - np.float32(dn[xl])
    dx[x] = _fma(r_up + r_dn, k1, r_mid * k2)
    # dy: [k1 2k1 k1] along the row, then [-1 0 1] down the column
    lu, mu, ru = np.float32(up[xl]), np.float32(up[x]), np.float32(up[xr])
    ld, md, rd = np.float32(dn[xl]), np.float32(dn[x]), np.float32(dn[xr])
    if fused:
        dy[x] = _smooth_fma(ld, md, rd, k1, k2) - _smooth_fma(lu, mu, ru, k1, k2)
    else:
        dy[x] = _smooth_plain(ld, md, rd, k1, k2) - _smooth_plain(lu, mu, ru, k1, k2)


@numba.njit(cache=True, nogil=True, inline="always")
def _sum3(q, xl, x, xr):
    return (np.float64(q[xl]) + np.float64(q[x])) + np.float64(q[xr])


@numba.njit(cache=True, nogil=True)
def _cov_row_sums(gray, r, k1, k2, dx, dy, qxx, qxy, qyy, sxx, sxy, syy):
    # Row r of the gradient products (Sobel 3x3, scaled as cornerMinEigenVal scales it), summed
    # over 3 columns in float64 with reflected borders, into sxx, sxy, syy. The edge columns
    # are done apart so that the loops over the others vectorise.
    rows, cols = gray.shape
    up = gray[_reflect(r - 1, rows)]
    mid = gray[r]
    dn = gray[_reflect(r + 1, rows)]
    # OpenCV's row filter for dy runs in vectors of 32 pixels with fused multiply-adds and
    # finishes a row's last cols % 32 pixels with plain float arithmetic: so must this.
    tail = (cols // 32) * 32
    _gradients(up, mid, dn, 1, 0, 1, tail > 0, k1, k2, dx, dy)
    for x in range(1, min(tail, cols - 1)):
        _gradients(up, mid, dn, x - 1, x, x + 1, True, k1, k2, dx, dy)
    for x in range(max(tail, 1), cols - 1):
        _gradients(up, mid, dn, x - 1, x, x + 1, False, k1, k2, dx, dy)
    _gradients(up, mid, dn, cols - 2, cols - 1, cols - 2, tail == cols, k1, k2, dx, dy)
    for x in range(cols):
        qxx[x] = dx[x] * dx[x]
        qxy[x] = dx[x] * dy[x]
        qyy[x] = dy[x] * dy[x]
    for x in (0, cols - 1):
        xl = x - 1 if x > 0 else 1
        xr = x + 1 if x < cols - 1 else cols - 2
        sxx[x] = _sum3(qxx, xl, x, xr)
        sxy[x] = _sum3(qxy, xl, x, xr)
        syy[x] = _sum3(qyy, xl, x, xr)
    for x in range(1, cols - 1):
        sxx[x] = _sum3(qxx, x - 1, x, x + 1)
        sxy[x] = _sum3(qxy, x - 1, x, x + 1)
        syy[x] = _sum3(qyy, x - 1, x, x + 1)


@numba.njit(cache=True, nogil=True)
def min_eigen_image(gray, eig):
    """``cv2.cornerMinEigenVal(gray, 3, 3)`` into ``eig`` (float32, same shape)."""
    rows, cols = gray.shape
    scale = 1.0 / (4.0 * 3.0 * 255.0)
    k1 = np.float32(scale)
    k2 = np.float32(2.0 * scale)
    dx = np.empty(cols, np.float32)
    dy = np.empty(cols, np.float32)
    q = np.empty((3, cols), np.float32)
    # Rows of 3-column sums of the products, for padded rows p - 2, p - 1, p (a ring).
    ring = np.empty((3, 3, cols), np.float64)
    total = np.zeros((3, cols), np.float64)
    half = np.float32(0.5)
    for p in range(rows + 2):
        # padded row p holds product row p - 1, reflected (BORDER_REFLECT_101)
        k = p % 3
        _cov_row_sums(gray, _reflect(p - 1, rows), k1, k2, dx, dy, q[0], q[1], q[2],
                      ring[k, 0], ring[k, 1], ring[k, 2])
        if p < 2:
            for c in range(3):
                for x in range(cols):
                    total[c, x] += ring[k, c, x]
            continue
        # boxFilter's column sum: running float64 sums, add the new row, emit, drop the oldest
        old = (p - 2) % 3
        out = eig[p - 2]
        for x in range(cols):
            s0 = total[0, x] + ring[k, 0, x]
            s1 = total[1, x] + ring[k, 1, x]
            s2 = total[2, x] + ring[k, 2, x]
            a = np.float32(s0) * half
            b = np.float32(s1)
            c = np.float32(s2) * half
            t = a - c
            out[x] = (a + c) - np.sqrt(t * t + b * b)
            total[0, x] = s0 - ring[old, 0, x]
            total[1, x] = s1 - ring[old, 1, x]
            total[2, x] = s2 - ring[old, 2, x]


@numba.njit(cache=True, nogil=True)
def _candidates(eig, bits, mask, has_mask, thr):
    # goodFeaturesToTrack's corner list for a threshold thr >= 0: pixels off the border above
    # thr (threshold TOZERO) that equal their 3x3 dilation. Returned as sort keys, the value's
    # float32 bits (``bits`` is eig viewed as int32; positive floats order as their bits) above
    # the pixel's address, so that sorting the keys in descending order is OpenCV's order
    # (value, then address, descending).
    rows, cols = eig.shape
    cap = 4096
    keys = np.empty(cap, np.int64)
    n = 0
    flags = np.zeros((cols + 15) // 8 * 8, np.uint8)
    words = flags.view(np.uint64)
    out = flags[1:cols - 1]
    for y in range(1, rows - 1):
        # Above thr, and no neighbour larger (neighbours at or below thr become 0 in OpenCV's
        # thresholded image, below v): branch-free on views indexed from 0 (so without
        # wrap-around tests), the loop vectorises.
        u0, u1, u2 = eig[y - 1, :], eig[y - 1, 1:], eig[y - 1, 2:]
        r0, r1, r2 = eig[y, :], eig[y, 1:], eig[y, 2:]
        d0, d1, d2 = eig[y + 1, :], eig[y + 1, 1:], eig[y + 1, 2:]
        for x in range(cols - 2):
            v = r1[x]
            out[x] = ((v > thr) & (v >= u0[x]) & (v >= u1[x]) & (v >= u2[x]) & (v >= r0[x])
                      & (v >= r2[x]) & (v >= d0[x]) & (v >= d1[x]) & (v >= d2[x]))
        if has_mask:
            m = mask[y]
            for x in range(1, cols - 1):
                flags[x] &= m[x] != 0
        if cap - n < cols:  # room for a whole row, so the loop below needs no test
            cap = 2 * cap + cols
            grown = np.empty(cap, np.int64)
            for k in range(n):  # not a slice copy (compile time: fasthessian._copy_rows)
                grown[k] = keys[k]
            keys = grown
        b = bits[y]
        base = y * cols
        for w in range(len(words)):
            if words[w] == 0:
                continue
            for x in range(8 * w, 8 * w + 8):
                if flags[x]:
                    keys[n] = (np.int64(b[x]) << 32) | (base + x)
                    n += 1
    return keys[:n]


@numba.njit(cache=True, nogil=True)
def _select(xs, ys, cols, rows, max_corners, min_distance):
    # The minimum-distance selection of goodFeaturesToTrack, in sorted order, as OpenCV does it
    # (a grid of cvRound(min_distance) cells, neighbours looked up in the 3x3 cells around).
    n = len(xs)
    out = np.empty((min(n, max_corners), 2), np.float32)
    k = 0
    if min_distance < 1:
        for i in range(out.shape[0]):
            out[i, 0] = xs[i]
            out[i, 1] = ys[i]
        return out
    cell = int(np.rint(min_distance))
    gw = (cols + cell - 1) // cell
    gh = (rows + cell - 1) // cell
    cap = 16
    grid = np.empty((gh * gw, cap, 2), np.float32)
    count = np.zeros(gh * gw, np.int64)
    d2 = min_distance * min_distance
    for i in range(n):
        x = xs[i]
        y = ys[i]
        xc = x // cell
        yc = y // cell
        good = True
        for yy in range(max(0, yc - 1), min(gh - 1, yc + 1) + 1):
            for xx in range(max(0, xc - 1), min(gw - 1, xc + 1) + 1):
                g = yy * gw + xx
                for j in range(count[g]):
                    dx = np.float32(x) - grid[g, j, 0]
                    dy = np.float32(y) - grid[g, j, 1]
                    if dx * dx + dy * dy < d2:
                        good = False
                        break
                if not good:
                    break
            if not good:
                break
        if good:
            g = yc * gw + xc
            grid[g, count[g], 0] = x
            grid[g, count[g], 1] = y
            count[g] += 1
            out[k, 0] = x
            out[k, 1] = y
            k += 1
            if k == max_corners:
                break
    return out[:k]


def good_features(gray: np.ndarray, *, max_corners: int, quality_level: float,
                  min_distance: float, mask: np.ndarray | None = None) -> np.ndarray:
    """``cv2.goodFeaturesToTrack(gray, ..., blockSize=3)`` as an (N, 2) float32 array of x, y."""
    import cv2

    gray = np.ascontiguousarray(gray)
    rows, cols = gray.shape
    if min(rows, cols) < _MIN_SIZE:
        return _opencv(gray, max_corners, quality_level, min_distance, mask)
    eig = np.empty((rows, cols), np.float32)
    min_eigen_image(gray, eig)
    top = cv2.minMaxLoc(eig, mask)[1]
    thr = np.float32(top * quality_level)  # cv::threshold takes the threshold as float
    if not thr >= 0:
        return _opencv(gray, max_corners, quality_level, min_distance, mask)
    keys = _candidates(eig, eig.view(np.int32), _NO_MASK if mask is None else mask,
                       mask is not None, thr)
    keys.sort()
    where = keys[::-1] & 0xFFFFFFFF
    return _select(where % cols, where // cols, cols, rows, int(max_corners),
                   float(min_distance))


def _opencv(gray, max_corners, quality_level, min_distance, mask) -> np.ndarray:
    import cv2

    corners = cv2.goodFeaturesToTrack(gray, maxCorners=max_corners, qualityLevel=quality_level,
                                      minDistance=min_distance, mask=mask, blockSize=3)
    return np.empty((0, 2), np.float32) if corners is None else corners.reshape(-1, 2)


_NO_MASK = np.ones((1, 1), np.uint8)
