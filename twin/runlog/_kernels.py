"""numba kernels of the run-log writer (window envelopes of the view stream)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def window_envelope(a, divider, mx, mn, last):
    """Max, min and last row of every window of ``divider`` rows.

    Parameters
    ----------
    a : ndarray (nw * divider, nf)
        Rows of consecutive ticks (any numeric dtype, C order).
    divider : int
        Rows per window.
    mx, mn, last : ndarray of float64 (nw, nf)
        Outputs, written in place.
    """
    nw, nf = mx.shape
    for w in range(nw):
        r0 = w * divider
        for j in range(nf):
            v = a[r0, j]
            hi = v
            lo = v
            for r in range(r0 + 1, r0 + divider):
                v = a[r, j]
                if v > hi:
                    hi = v
                if v < lo:
                    lo = v
            mx[w, j] = hi
            mn[w, j] = lo
            last[w, j] = a[r0 + divider - 1, j]


def envelope(a: np.ndarray, divider: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(max, min, last)`` float64 arrays ``(len(a) // divider, nf)`` of ``a (n, nf)``."""
    nw = len(a) // divider
    mx = np.empty((nw, a.shape[1]))
    mn = np.empty_like(mx)
    last = np.empty_like(mx)
    if nw:
        window_envelope(np.ascontiguousarray(a), divider, mx, mn, last)
    return mx, mn, last


@njit(cache=True)
def fill_frames(out, template, head_off, stamp_off, val_off, val_start, val_count, values_u8, t_ns, seq):
    """Write ``nw`` view frames: copies of ``template`` with times and values filled in.

    Parameters
    ----------
    out : ndarray of uint8 (nw, frame_size)
        Output frames, written in place.
    template : ndarray of uint8 (frame_size,)
        One frame of Message records with zero times and values.
    head_off, stamp_off, val_off : ndarray of int64 (ntopic,)
        Byte offsets in the frame of each record, of its CDR ``stamp.sec`` and of its
        first float64 value.
    val_start, val_count : ndarray of int64 (ntopic,)
        Columns of ``values`` that belong to each topic.
    values_u8 : ndarray of uint8 (nw, 8 * ncol)
        float64 values (little-endian bytes) of every window.
    t_ns : ndarray of int64 (nw,)
        log time of every window (ns).
    seq : ndarray of int64 (nw,)
        Message sequence number of every window.
    """
    nw, fs = out.shape
    for w in range(nw):
        for k in range(fs):
            out[w, k] = template[k]
        t = t_ns[w]
        sec = t // 1_000_000_000
        nsec = t - sec * 1_000_000_000
        for i in range(head_off.shape[0]):
            h = head_off[i]
            for b in range(4):
                out[w, h + 11 + b] = (seq[w] >> (8 * b)) & 0xFF
            for b in range(8):
                byte = (t >> (8 * b)) & 0xFF
                out[w, h + 15 + b] = byte
                out[w, h + 23 + b] = byte
            s = stamp_off[i]
            for b in range(4):
                out[w, s + b] = (sec >> (8 * b)) & 0xFF
                out[w, s + 4 + b] = (nsec >> (8 * b)) & 0xFF
            v = val_off[i]
            c0 = 8 * val_start[i]
            for b in range(8 * val_count[i]):
                out[w, v + b] = values_u8[w, c0 + b]
