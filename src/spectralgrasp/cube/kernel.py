"""The fused reconstruction kernel: gather + dark/gain calibration + bilinear resampling + clip.

One pass over the output, parallel over output rows (numba `prange`). For output row i the
caller has already worked out, in plain numpy (see `reconstruct.py`):

- the two frames that bracket the row's motor angle and the weight between them
  (`f_lo`, `f_hi`, `w_f`: value = (1 - w_f) frame[f_lo] + w_f frame[f_hi]),
- the two white-reference bins that bracket it (`k_lo`, `k_hi`, `w_k`, per-angle white only),
- a row flag (gap / outside) for rows that cannot be filled at all,
- for each output pixel j the fractional sensor column `u[i, j]`.

Per row the kernel first builds one calibrated sensor line L[c, b] (interpolated between the
two frames in angle, dark-subtracted, multiplied by the gain at the row's angle) over just the
sensor columns the row needs, stored column-major (the transpose from the sensor's band-major
layout happens here, in L2-resident blocks), then resamples it along u into the output row,
band-last, with contiguous vector loops.
Dead sensor elements are replaced while the line is built (bad-pixel replacement, see
radiometry.bad_pixel_replacement): after a band's columns are calibrated in one vector loop, the
few dead elements of that band are overwritten by the interpolation of their good neighbours'
calibrated values, read through the replacement table. Only dead elements are touched, so the
vector loops stay as they are.
Interpolating in angle first and along u second is exactly bilinear interpolation on the raw
(theta, u) grid. Each output value is written once; NaN and the flag mark what cannot be filled.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Bit flags of the per-pixel `flags` array (0 = valid).
FLAG_GAP = np.uint8(1)  # no two frames close enough in angle bracket the row
FLAG_SATURATED = np.uint8(2)  # a contributing raw value reached saturation_dn
FLAG_DEAD = np.uint8(4)  # a contributing sensor element is dead (see radiometry)
FLAG_OUTSIDE = np.uint8(8)  # the grid point is not seen by the sensor / facet
FLAG_REPAIRED = np.uint8(16)  # a contributing element was dead and replaced: the pixel stays VALID
FLAG_OFF_FACET = np.uint8(32)  # the row's ray meets the prism beyond the facet in use (its vertex)
FLAG_NAMES = {
    "gap": FLAG_GAP,
    "saturated": FLAG_SATURATED,
    "dead": FLAG_DEAD,
    "outside": FLAG_OUTSIDE,
    "repaired": FLAG_REPAIRED,
    "off_facet": FLAG_OFF_FACET,
}
# The flags that make a pixel invalid (all but FLAG_REPAIRED).
FLAG_INVALID = np.uint8(FLAG_GAP | FLAG_SATURATED | FLAG_DEAD | FLAG_OUTSIDE | FLAG_OFF_FACET)
# radiometry.COLUMN_REPAIRED / COLUMN_DEAD (repeated: numba needs them as module constants).
_COL_REPAIRED = np.uint8(1)
_COL_DEAD = np.uint8(2)

# Columns within this many pixels outside [0, width - 1] are clamped to the edge instead of
# being marked outside: rounding of u_for_x (its inverse table: ~1e-5 px) at the swath edge.
_U_EDGE_EPS = 1e-3


@njit(parallel=True, cache=True, fastmath=False)
def reconstruct_kernel(
    frames,
    band_idx,
    dark,
    gain,
    per_angle,
    f_lo,
    f_hi,
    w_f,
    k_lo,
    k_hi,
    w_k,
    row_flag,
    u,
    rep_lo,
    rep_hi,
    rep_w,
    rep_start,
    rep_cols,
    col_state,
    saturation_dn,
    n_threads,
    out,
    flags,
):
    """Fill `out` (H, W, B) float32 and `flags` (H, W) uint8 in place.

    frames            uint16  (n_frames, n_bands_all, width)  sensor layout
    band_idx          int64   (B,)          sensor rows to keep
    dark              float32 (B, width)    mean dark of the kept rows
    gain              float32 (n_white, B, width)  rho / (white - dark) per white bin (0 at dead)
    per_angle         bool                  interpolate the gain between bins k_lo, k_hi
    f_lo, f_hi        int64   (H,);  w_f float32 (H,)
    k_lo, k_hi        int64   (H,);  w_k float32 (H,)
    row_flag          uint8   (H,)          nonzero: the whole row is invalid with this flag
    u                 float64 (H, W)        fractional sensor column of each output pixel
    rep_lo, rep_hi    int64   (B, width)    bad-pixel replacement (radiometry.BadPixelReplacement):
    rep_w             float32 (B, width)      element (b, c) takes (1 - w) value(lo) + w value(hi)
    rep_start         int64   (B + 1,)      dead elements of band b: rep_cols[rep_start[b]:rep_start[b + 1]]
    rep_cols          int64   (K,)
    col_state         uint8   (width,)      bit 1: a band replaced at this column; bit 2: unrepairable
    n_threads         int                   numba.get_num_threads() (not callable in a cached kernel)
    """
    H, W, B = out.shape
    width = frames.shape[2]
    # The line is stored column-major, line[c * bstride + b], so that resampling reads and
    # writes whole spectra contiguously. The stride is padded past a multiple of 16 floats so
    # that neighbouring columns do not share L1 cache sets.
    bstride = (B + 15) // 16 * 16 + 16
    n_chunks = min(H, 4 * n_threads)
    for chunk in prange(n_chunks):
        # Scratch allocated once per chunk, not per row (large allocations cost page faults).
        line = np.empty(width * bstride, dtype=np.float32)
        group = np.empty((_GROUP, width + 16), dtype=np.float32)
        max_a = np.empty(width, dtype=np.uint16)
        max_b = np.empty(width, dtype=np.uint16)
        ul = np.empty(W, dtype=np.int64)
        wu = np.empty(W, dtype=np.float32)
        r0 = chunk * H // n_chunks
        r1 = (chunk + 1) * H // n_chunks
        for i in range(r0, r1):
            if row_flag[i] != 0:
                _fill_invalid(out, flags, i, 0, W, row_flag[i])
                continue
            # Sensor columns of each output pixel, and the span [c0, c1] this row reads.
            c0 = width
            c1 = -1
            for j in range(W):
                uj = u[i, j]
                if uj >= -_U_EDGE_EPS and uj <= width - 1 + _U_EDGE_EPS:
                    uj = min(max(uj, 0.0), width - 1.0)
                    c = min(int(uj), width - 2)
                    ul[j] = c
                    wu[j] = np.float32(uj - c)
                    c0 = min(c0, c)
                    c1 = max(c1, c + 1)
                else:
                    ul[j] = -1
            if c1 >= c0:
                _calibrated_line(
                    frames,
                    band_idx,
                    dark,
                    gain,
                    per_angle,
                    f_lo[i],
                    f_hi[i],
                    w_f[i],
                    k_lo[i],
                    k_hi[i],
                    w_k[i],
                    c0,
                    c1,
                    line,
                    bstride,
                    group,
                    max_a,
                    max_b,
                    rep_lo,
                    rep_hi,
                    rep_w,
                    rep_start,
                    rep_cols,
                )
            _resample_row(line, bstride, c0, ul, wu, col_state, max_a, max_b, w_f[i], saturation_dn, i, out, flags)


_GROUP = 16  # bands calibrated together before they are transposed into the line


@njit(cache=True, fastmath=False, inline="always")
def _fill_invalid(out, flags, i, j0, j1, flag):
    nan = np.float32(np.nan)
    for j in range(j0, j1):
        flags[i, j] = flag
        for b in range(out.shape[2]):
            out[i, j, b] = nan


@njit(cache=True, fastmath=False, inline="always")
def _calibrated_at(frames, bb, b, x, fa, fb, wa, wb, dark, gain, per_angle, ka, kb, va, vb):
    """One element's calibrated value (band row bb = band_idx[b], column x), as in the line."""
    r = np.float32(frames[fa, bb, x]) * wa + np.float32(frames[fb, bb, x]) * wb - dark[b, x]
    if per_angle:
        return r * (gain[ka, b, x] * va + gain[kb, b, x] * vb)
    return r * gain[0, b, x]


@njit(cache=True, fastmath=False)
def _calibrated_line(
    frames,
    band_idx,
    dark,
    gain,
    per_angle,
    fa,
    fb,
    wb,
    ka,
    kb,
    vb,
    c0,
    c1,
    line,
    bstride,
    group,
    max_a,
    max_b,
    rep_lo,
    rep_hi,
    rep_w,
    rep_start,
    rep_cols,
):
    """line[(c - c0) * bstride + b] = ((1 - wb) frame[fa] + wb frame[fb] - dark) * gain(theta),
    for c in [c0, c1], dead elements replaced by their neighbours' interpolation;
    max_a/max_b[c - c0]: the largest raw value over the bands in each frame, of the elements
    the column's values were computed from (a replaced element's neighbours, not itself: a hot
    element reads saturation whatever the light).

    Bands are calibrated in groups of _GROUP along the sensor row (contiguous, vectorised:
    every inner loop runs over a slice from 0, so LLVM drops the wraparound checks), then each
    group is transposed into the column-major line.
    """
    nc = c1 - c0 + 1
    wa = np.float32(1.0) - wb
    va = np.float32(1.0) - vb
    ma = max_a[:nc]
    mb = max_b[:nc]
    ma[:] = 0
    mb[:] = 0
    n_bands = band_idx.shape[0]
    for b0 in range(0, n_bands, _GROUP):
        ng = min(_GROUP, n_bands - b0)
        for gi in range(ng):
            b = b0 + gi
            bb = band_idx[b]
            ra = frames[fa, bb, c0 : c1 + 1]
            rb = frames[fb, bb, c0 : c1 + 1]
            d = dark[b, c0 : c1 + 1]
            t = group[gi, :nc]
            if per_angle:
                gl = gain[ka, b, c0 : c1 + 1]
                gh = gain[kb, b, c0 : c1 + 1]
                for c in range(nc):
                    t[c] = (np.float32(ra[c]) * wa + np.float32(rb[c]) * wb - d[c]) * (gl[c] * va + gh[c] * vb)
            else:
                g = gain[0, b, c0 : c1 + 1]
                for c in range(nc):
                    t[c] = (np.float32(ra[c]) * wa + np.float32(rb[c]) * wb - d[c]) * g[c]
            q0 = rep_start[b]
            q1 = rep_start[b + 1]
            if q0 == q1:  # the usual case: no dead element in this band
                for c in range(nc):
                    ma[c] = max(ma[c], ra[c])
                    mb[c] = max(mb[c], rb[c])
            else:
                _replace_dead(
                    frames,
                    bb,
                    b,
                    fa,
                    fb,
                    wa,
                    wb,
                    dark,
                    gain,
                    per_angle,
                    ka,
                    kb,
                    va,
                    vb,
                    c0,
                    nc,
                    ra,
                    rb,
                    t,
                    ma,
                    mb,
                    rep_lo,
                    rep_hi,
                    rep_w,
                    rep_cols,
                    q0,
                    q1,
                )
        for c in range(nc):
            dst = line[c * bstride + b0 : c * bstride + b0 + ng]
            for gi in range(ng):
                dst[gi] = group[gi, c]


@njit(cache=True, fastmath=False)
def _replace_dead(
    frames,
    bb,
    b,
    fa,
    fb,
    wa,
    wb,
    dark,
    gain,
    per_angle,
    ka,
    kb,
    va,
    vb,
    c0,
    nc,
    ra,
    rb,
    t,
    ma,
    mb,
    rep_lo,
    rep_hi,
    rep_w,
    rep_cols,
    q0,
    q1,
):
    """One band with dead elements rep_cols[q0:q1] (increasing): the saturation maxima over the
    good columns between them, and for each dead one in [c0, c0 + nc) its value t and maxima from
    the neighbours it is replaced by. Their columns may lie outside [c0, c1], so their values are
    computed directly (_calibrated_at)."""
    start = 0
    for q in range(q0, q1 + 1):
        stop = nc if q == q1 else min(max(rep_cols[q] - c0, 0), nc)
        for c in range(start, stop):  # good columns up to the next dead one
            ma[c] = max(ma[c], ra[c])
            mb[c] = max(mb[c], rb[c])
        if q == q1:
            break
        c = rep_cols[q]
        start = max(start, min(max(c - c0 + 1, 0), nc))
        lo = rep_lo[b, c]
        if c < c0 or c >= c0 + nc or lo < 0:  # not read by this row, or unrepairable (flagged dead)
            continue
        hi = rep_hi[b, c]
        w = rep_w[b, c]
        k = c - c0
        v = _calibrated_at(frames, bb, b, lo, fa, fb, wa, wb, dark, gain, per_angle, ka, kb, va, vb)
        m_a = frames[fa, bb, lo]
        m_b = frames[fb, bb, lo]
        if w > 0:
            vh = _calibrated_at(frames, bb, b, hi, fa, fb, wa, wb, dark, gain, per_angle, ka, kb, va, vb)
            v = v * (np.float32(1.0) - w) + vh * w
            m_a = max(m_a, frames[fa, bb, hi])
            m_b = max(m_b, frames[fb, bb, hi])
        t[k] = v
        ma[k] = max(ma[k], m_a)
        mb[k] = max(mb[k], m_b)


@njit(cache=True, fastmath=False)
def _resample_row(line, bstride, c0, ul, wu, col_state, max_a, max_b, wb, saturation_dn, i, out, flags):
    """out[i, j, :] = the line interpolated at column u_j (band-last), clipped to [0, 2]."""
    B = out.shape[2]
    # A frame with zero weight does not contribute, so its saturation does not count.
    sat_a = saturation_dn if wb < 1 else 65536
    sat_b = saturation_dn if wb > 0 else 65536
    lo_clip = np.float32(0.0)
    hi_clip = np.float32(2.0)
    for j in range(ul.shape[0]):
        c = ul[j]
        if c < 0:
            _fill_invalid(out, flags, i, j, j + 1, FLAG_OUTSIDE)
            continue
        w1 = wu[j]
        w0 = np.float32(1.0) - w1
        k = c - c0
        fl = np.uint8(0)
        st = np.uint8(0)  # bad-pixel state of the columns that contribute
        if w0 > 0:
            st |= col_state[c]
        if w1 > 0:
            st |= col_state[c + 1]
        if st & _COL_DEAD:
            fl |= FLAG_DEAD
        if (w0 > 0 and (max_a[k] >= sat_a or max_b[k] >= sat_b)) or (
            w1 > 0 and (max_a[k + 1] >= sat_a or max_b[k + 1] >= sat_b)
        ):
            fl |= FLAG_SATURATED
        if st & _COL_REPAIRED:
            fl |= FLAG_REPAIRED
        if fl & FLAG_INVALID:
            _fill_invalid(out, flags, i, j, j + 1, fl)
            continue
        flags[i, j] = fl
        la = line[k * bstride : k * bstride + B]
        lb = line[(k + 1) * bstride : (k + 1) * bstride + B]
        o = out[i, j]
        for b in range(B):
            o[b] = min(max(la[b] * w0 + lb[b] * w1, lo_clip), hi_clip)


@njit(parallel=True, cache=True, fastmath=False)
def gain_table_kernel(white_dn, dark_dn, white_refl, dead, band_idx, out):
    """out[k, b, c] = rho[bb] / (white[k, bb, c] - dark[bb, c]) for bb = band_idx[b]; 0 if dead."""
    n_w = white_dn.shape[0]
    width = white_dn.shape[2]
    B = band_idx.shape[0]
    for kb in prange(n_w * B):
        k = kb // B
        bb = band_idx[kb % B]
        w = white_dn[k, bb]
        d = dark_dn[bb]
        o = out[k, kb % B]
        rho = white_refl[bb]
        for c in range(width):
            o[c] = np.float32(0.0) if dead[bb, c] else rho / (w[c] - d[c])
