# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled kernel of the maximum-consensus search (:mod:`rfcompass.localization.consensus`).

Branch and bound over boxes of (x, y, θ), one level at a time. A box carries the rows still
undecided in it — those whose boundary may cross it. A row that holds everywhere in a box holds
in all of its children and one that holds nowhere never comes back, so a child evaluates only its
parent's undecided rows: a handful once boxes are small. That loop over (box, row) pairs, each
with its own operands, is what numpy cannot express without gathering every operand per pair
(and paying its per-call cost at every level), hence this kernel.

Row r holds at (x, y, θ) when ``nx·x + ny·y − h + a2·cos θ + a3·sin θ < 0`` (a comparison in
the half-plane form of :mod:`rfcompass.localization.rows`: a2 cos θ + a3 sin θ = n·R(θ)u).
Boxes are cells of a regular grid per level, named by integer indices, so a centre is computed
the same way wherever it is needed (:func:`centres`, :func:`holding`).
"""

import numpy as np

from libc.math cimport cos, fabs, hypot, sin
from libc.stdint cimport int32_t, int64_t, uint64_t
from libc.stdlib cimport free, malloc

# Row fields, packed per row for locality.
cdef enum:
    NX = 0
    NY = 1
    H = 2
    A2 = 3
    A3 = 4
    AMP = 5
    NF = 6


cdef inline uint64_t _splitmix64(uint64_t x) noexcept nogil:
    x += <uint64_t>0x9E3779B97F4A7C15
    x = (x ^ (x >> 30)) * <uint64_t>0xBF58476D1CE4E5B9
    x = (x ^ (x >> 27)) * <uint64_t>0x94D049BB133111EB
    return x ^ (x >> 31)


def row_hashes(int n):
    """(n,) uint64 weights; their sum (mod 2⁶⁴) over the rows holding at a point names its cell.

    Two different cells share a name with probability about 2⁻⁶⁴ per pair of cells.
    """
    out = np.empty(n, dtype=np.uint64)
    cdef uint64_t[::1] w = out
    cdef int r
    for r in range(n):
        w[r] = _splitmix64(<uint64_t>r)
    return out


def holding(const double[:, ::1] rows, const double[:, ::1] points):
    """(n, R) bool: which rows hold (strictly) at each point (x, y, θ), in the search's arithmetic.

    ``rows`` is (R, 5): nx, ny, h, a2, a3.
    """
    cdef Py_ssize_t n = points.shape[0], R = rows.shape[0], i, r
    out = np.empty((n, R), dtype=bool)
    cdef unsigned char[:, ::1] o = out.view(np.uint8)
    cdef double x, y, ct, st
    for i in range(n):
        x, y = points[i, 0], points[i, 1]
        ct, st = cos(points[i, 2]), sin(points[i, 2])
        for r in range(R):
            o[i, r] = (rows[r, 0] * x + rows[r, 1] * y - rows[r, 2]) + (rows[r, 3] * ct + rows[r, 4] * st) < 0
    return out


cdef class _Boxes:
    """A level's boxes: grid indices, rows known to hold everywhere (count, hash), undecided rows (CSR)."""

    cdef object idx_a, base_a, hash_a, start_a, row_a
    cdef int64_t[:, ::1] idx
    cdef int32_t[::1] base
    cdef uint64_t[::1] hash
    cdef int64_t[::1] start
    cdef int32_t[::1] row

    def __init__(self, Py_ssize_t boxes, Py_ssize_t pairs):
        self.reserve(boxes, pairs)

    cdef reserve(self, Py_ssize_t boxes, Py_ssize_t pairs):
        if self.idx_a is None or len(self.base_a) < boxes:
            n = max(boxes, 2 * (len(self.base_a) if self.base_a is not None else 0), 64)
            self.idx_a = np.empty((n, 3), dtype=np.int64)
            self.base_a = np.empty(n, dtype=np.int32)
            self.hash_a = np.empty(n, dtype=np.uint64)
            self.start_a = np.empty(n + 1, dtype=np.int64)
            self.idx, self.base, self.hash, self.start = self.idx_a, self.base_a, self.hash_a, self.start_a
        if self.row_a is None or len(self.row_a) < pairs:
            n = max(pairs, 2 * (len(self.row_a) if self.row_a is not None else 0), 1024)
            self.row_a = np.empty(n, dtype=np.int32)
            self.row = self.row_a


cdef inline double _centre(double lo, int64_t i, double half) noexcept nogil:
    return lo + (2 * i + 1) * half


cdef void _first_level_tables(const double* rw, Py_ssize_t R, const double[::1] lo, const double* half,
                              const int64_t* fac, bint use_theta, double cphi, double sphi, const double* ac,
                              double* t_lin, double* t_g) noexcept:
    """Row terms of the first level's boxes: the children of the root are a full grid."""
    cdef Py_ssize_t jx, jy, jt, r
    cdef double x, y, ct, st, g, gq, gc
    cdef const double* rr
    cdef double* out
    for jx in range(fac[0]):
        x = _centre(lo[0], jx, half[0])
        for jy in range(fac[1]):
            y = _centre(lo[1], jy, half[1])
            out = t_lin + (jx * fac[1] + jy) * R
            for r in range(R):
                rr = rw + NF * r
                out[r] = rr[NX] * x + rr[NY] * y - rr[H]
    for jt in range(fac[2]):
        out = t_g + 3 * jt * R
        if use_theta:
            ct = cos(_centre(lo[2], jt, half[2]))
            st = sin(_centre(lo[2], jt, half[2]))
        else:
            ct, st = 1.0, 0.0
        for r in range(R):
            rr = rw + NF * r
            g = rr[A2] * ct + rr[A3] * st
            out[r] = g
            if use_theta:
                gq = fabs(rr[A2] * st - rr[A3] * ct) * sphi
                gc = g * cphi
                out[R + r] = rr[AMP] if g >= ac[r] else gc + gq
                out[2 * R + r] = -rr[AMP] if g <= -ac[r] else gc - gq
            else:
                out[R + r] = g
                out[2 * R + r] = g


def search(const double[:, ::1] rows, const double[:, ::1] bn, const double[::1] bh,
           const double[::1] lo, const double[::1] span, const int64_t[::1] grid,
           const double[::1] res, bint use_theta, int64_t max_boxes, int64_t max_work):
    """Run the search; see :func:`rfcompass.localization.consensus.max_consensus`.

    Parameters
    ----------
    rows : (R, 5) float64, nx, ny, h, a2, a3 per row.
    bn, bh : (Bc, 2), (Bc,) half-planes ``bn·c ≤ bh`` bounding the centre.
    lo, span : (3,) lower corner and edge lengths of the box that holds the search domain.
    grid : (3,) int64, how many boxes the domain is first cut into along x, y and θ.
    res : (3,) a box is split along an axis while its half-width there exceeds this.
    use_theta : False when every part tag is at the centre (θ is not observable).
    max_boxes : boxes kept per level at most (those with the highest upper bounds).
    max_work : (box, row) evaluations over the whole search at most.

    Returns
    -------
    best : int, the most rows found holding at one sampled point (-1 if no point was sampled).
    complete : bool, False when ``max_work`` stopped the search before the resolution.
    hashes : (n,) uint64, the cell of each sampled point that reached ``best`` (see :func:`row_hashes`).
    volumes : (n,) float64, the volume of the box each of those points is the centre of.
    points : (n, 3) float64, the points.
    work : int, (box, row) evaluations made.
    """
    cdef Py_ssize_t R = rows.shape[0], Bc = bh.shape[0]
    cdef Py_ssize_t r, q, p, j, c, k, a, n_child, jx, jy, jt
    W_arr = row_hashes(R)
    cdef uint64_t[::1] W = W_arr
    cdef double* rw = <double*>malloc((NF * R + 2 * R + 1) * sizeof(double))
    if rw == NULL:
        raise MemoryError()
    cdef double* sp = rw + NF * R  # per level: |nx|·hx + |ny|·hy
    cdef double* ac = sp + R  # per level: amp·cos(hθ)
    cdef int64_t g0 = grid[0] * grid[1], g2 = grid[2] if use_theta else 1
    # First level: a·x + b·y − h per x-y cell and row; g, max g, min g per θ cell and row.
    cdef double* t_lin = <double*>malloc((g0 * R + 3 * g2 * R + 1) * sizeof(double))
    if t_lin == NULL:
        free(rw)
        raise MemoryError()
    cdef double* t_g = t_lin + g0 * R
    cdef double* tl
    cdef double* tg
    for r in range(R):
        rw[NF * r + NX] = rows[r, 0]
        rw[NF * r + NY] = rows[r, 1]
        rw[NF * r + H] = rows[r, 2]
        rw[NF * r + A2] = rows[r, 3]
        rw[NF * r + A3] = rows[r, 4]
        rw[NF * r + AMP] = hypot(rows[r, 3], rows[r, 4])

    # Parents of the first level: one box over the whole domain with every row undecided.
    cdef _Boxes par = _Boxes(1, R), kid = _Boxes(1, R)
    cdef Py_ssize_t P = 1
    for a in range(3):
        par.idx[0, a] = 0
    par.base[0] = 0
    par.hash[0] = 0
    par.start[0] = 0
    par.start[1] = R
    for r in range(R):
        par.row[r] = <int32_t>r

    cdef double half[3]
    cdef int64_t fac[3]
    cdef int64_t cells[3]
    for a in range(3):
        half[a] = span[a] / 2
        fac[a] = grid[a] if (a < 2 or use_theta) else 1
        cells[a] = 1

    # Per child box: upper and lower bound, signature hash at its centre, pure (lies in one cell).
    ub_a = np.empty(64, dtype=np.int32)
    lb_a = np.empty(64, dtype=np.int32)
    sig_a = np.empty(64, dtype=np.uint64)
    pure_a = np.empty(64, dtype=np.int8)
    cdef int32_t[::1] ub = ub_a, lb = lb_a
    cdef uint64_t[::1] sig = sig_a
    cdef signed char[::1] pure = pure_a
    # Candidates: centres that reached the best count.
    ch_a = np.empty(256, dtype=np.uint64)
    cv_a = np.empty(256)
    cp_a = np.empty((256, 3))
    cdef uint64_t[::1] ch = ch_a
    cdef double[::1] cv = cv_a
    cdef double[:, ::1] cp = cp_a
    cdef Py_ssize_t n_cand = 0
    hist_a = np.zeros(R + 2, dtype=np.int64)
    cdef int64_t[::1] hist = hist_a
    # cos and sin of the θ centres of the current level, computed once each.
    trig_a = np.empty((8, 2))
    done_a = np.zeros(8, dtype=np.int8)
    cdef double[:, ::1] trig = trig_a
    cdef signed char[::1] done = done_a

    cdef int best = -1, need
    cdef bint complete = True
    cdef int64_t evaluated = 0, m, npairs, cursor, n_keep, top_lb, thr_ub, above, room, level = 0
    cdef int64_t ix, iy, it, q0, q1
    cdef double x, y, ct, st, cphi = 1.0, sphi = 0.0, lin, g, gq, gc, spread, vol, lc, sc
    cdef double* rr
    cdef int ne, nu, ns, n_out, slack, f_sat, f_every, f_some
    cdef uint64_t hs, he
    cdef bint reach, inside, centre_in

    try:
        while True:
            m = fac[0] * fac[1] * fac[2]
            npairs = par.start[P]
            if level > 0 and evaluated + npairs * m > max_work:
                complete = False
                break
            for a in range(3):
                half[a] = half[a] / fac[a]
                cells[a] *= fac[a]
            if use_theta:
                cphi, sphi = cos(half[2]), sin(half[2])
                if cells[2] > len(done_a):
                    trig_a = np.empty((cells[2], 2))
                    done_a = np.zeros(cells[2], dtype=np.int8)
                    trig, done = trig_a, done_a
                else:
                    done_a[:] = 0
            for r in range(R):
                rr = rw + NF * r
                sp[r] = fabs(rr[NX]) * half[0] + fabs(rr[NY]) * half[1]
                ac[r] = rr[AMP] * cphi
            n_child = P * m
            kid.reserve(n_child, npairs * m + 1)  # + 1: a row index is written before it is counted
            if len(ub_a) < n_child:
                ub_a = np.empty(2 * n_child, dtype=np.int32)
                lb_a = np.empty(2 * n_child, dtype=np.int32)
                sig_a = np.empty(2 * n_child, dtype=np.uint64)
                pure_a = np.empty(2 * n_child, dtype=np.int8)
                ub, lb, sig, pure = ub_a, lb_a, sig_a, pure_a
            if level == 0:
                _first_level_tables(rw, R, lo, half, fac, use_theta, cphi, sphi, ac, t_lin, t_g)
            cursor = 0
            top_lb = -1
            c = 0
            for p in range(P):
                q0, q1 = par.start[p], par.start[p + 1]
                for jx in range(fac[0]):
                    for jy in range(fac[1]):
                        for jt in range(fac[2]):
                            ix = par.idx[p, 0] * fac[0] + jx
                            iy = par.idx[p, 1] * fac[1] + jy
                            it = par.idx[p, 2] * fac[2] + jt
                            kid.idx[c, 0] = ix
                            kid.idx[c, 1] = iy
                            kid.idx[c, 2] = it
                            x = _centre(lo[0], ix, half[0])
                            y = _centre(lo[1], iy, half[1])
                            if use_theta:
                                if not done[it]:
                                    trig[it, 0] = cos(_centre(lo[2], it, half[2]))
                                    trig[it, 1] = sin(_centre(lo[2], it, half[2]))
                                    done[it] = 1
                                ct, st = trig[it, 0], trig[it, 1]
                            else:
                                ct, st = 1.0, 0.0
                            ne = nu = ns = n_out = 0
                            hs = he = 0
                            kid.start[c] = cursor
                            # A box whose bound falls below the best count cannot hold a better
                            # cell nor tie it: its evaluation stops there.
                            slack = par.base[p] + <int>(q1 - q0) - best
                            if level == 0:
                                # The first level is a full grid: its rows' terms come from
                                # tables per x-y cell and per θ cell (the same arithmetic).
                                tl = t_lin + (jx * fac[1] + jy) * R
                                tg = t_g + 3 * jt * R
                                for r in range(R):
                                    lin = tl[r]
                                    f_sat = lin + tg[r] < 0
                                    f_every = lin + sp[r] + tg[R + r] <= 0
                                    f_some = lin - sp[r] + tg[2 * R + r] <= 0
                                    # Counted without branches: which way a row goes is a coin toss.
                                    ns += f_sat
                                    hs += W[r] * <uint64_t>f_sat
                                    ne += f_every
                                    he += W[r] * <uint64_t>f_every
                                    f_some = f_some & (1 - f_every)
                                    kid.row[cursor] = <int32_t>r
                                    cursor += f_some
                                    nu += f_some
                                    n_out += 1 - f_every - f_some
                            for q in range(q0, q0 if level == 0 else q1):
                                r = par.row[q]
                                rr = rw + NF * r
                                lin = rr[NX] * x + rr[NY] * y - rr[H]
                                g = rr[A2] * ct + rr[A3] * st
                                f_sat = lin + g < 0  # strict: a centre on a boundary is in no cell
                                # Closed-form extremes of a2 cos + a3 sin over the box's θ interval.
                                gq = fabs(rr[A2] * st - rr[A3] * ct) * sphi
                                gc = g * cphi
                                f_every = lin + sp[r] + (rr[AMP] if g >= ac[r] else gc + gq) <= 0
                                f_some = lin - sp[r] + (-rr[AMP] if g <= -ac[r] else gc - gq) <= 0
                                ns += f_sat
                                hs += W[r] * <uint64_t>f_sat
                                ne += f_every
                                he += W[r] * <uint64_t>f_every
                                f_some = f_some & (1 - f_every)
                                kid.row[cursor] = <int32_t>r
                                cursor += f_some
                                nu += f_some
                                n_out += 1 - f_every - f_some
                                if n_out > slack:
                                    break
                            evaluated += ne + nu + n_out
                            if n_out > slack:
                                cursor = kid.start[c]
                                ub[c] = -2
                                lb[c] = -1
                                pure[c] = 0
                                c += 1
                                continue
                            reach = inside = centre_in = True
                            for k in range(Bc):
                                lc = bn[k, 0] * x + bn[k, 1] * y - bh[k]
                                sc = fabs(bn[k, 0]) * half[0] + fabs(bn[k, 1]) * half[1]
                                if lc - sc > 0:
                                    reach = False
                                if lc + sc > 0:
                                    inside = False
                                if lc > 0:
                                    centre_in = False
                            kid.base[c] = par.base[p] + ne
                            kid.hash[c] = par.hash[p] + he
                            ub[c] = (par.base[p] + ne + nu) if reach else -1
                            lb[c] = (par.base[p] + ns) if centre_in else -1
                            sig[c] = par.hash[p] + hs
                            pure[c] = inside and nu == 0
                            if lb[c] > top_lb:
                                top_lb = lb[c]
                            c += 1
            kid.start[n_child] = cursor

            # The centres that reach the best count so far are the candidates.
            if top_lb > best:
                best = <int>top_lb
                n_cand = 0
            vol = 2 * half[0] * 2 * half[1] * ((2 * half[2]) if use_theta else 1.0)
            if best >= 0:
                for c in range(n_child):
                    if lb[c] == best:
                        if n_cand == len(cv_a):
                            ch_a = np.concatenate([ch_a, np.empty(n_cand, dtype=np.uint64)])
                            cv_a = np.concatenate([cv_a, np.empty(n_cand)])
                            cp_a = np.concatenate([cp_a, np.empty((n_cand, 3))])
                            ch, cv, cp = ch_a, cv_a, cp_a
                        ch[n_cand] = sig[c]
                        cv[n_cand] = vol
                        cp[n_cand, 0] = _centre(lo[0], kid.idx[c, 0], half[0])
                        cp[n_cand, 1] = _centre(lo[1], kid.idx[c, 1], half[1])
                        cp[n_cand, 2] = _centre(lo[2], kid.idx[c, 2], half[2]) if use_theta else 0.0
                        n_cand += 1

            # Keep the boxes that might hold a better cell: at most max_boxes, the highest bounds
            # first (ties in box order).
            n_keep = 0
            for c in range(n_child):
                if ub[c] > best and not pure[c]:
                    n_keep += 1
                else:
                    ub[c] = -2  # dropped
            if n_keep > max_boxes:
                for k in range(R + 2):
                    hist[k] = 0
                for c in range(n_child):
                    if ub[c] >= 0:
                        hist[ub[c]] += 1
                above = 0
                thr_ub = R + 1
                while above + hist[thr_ub] <= max_boxes:
                    above += hist[thr_ub]
                    thr_ub -= 1
                room = max_boxes - above  # boxes with ub == thr_ub still kept, in box order
                for c in range(n_child):
                    if ub[c] >= 0 and ub[c] < thr_ub:
                        ub[c] = -2
                    elif ub[c] == thr_ub:
                        if room > 0:
                            room -= 1
                        else:
                            ub[c] = -2
                n_keep = max_boxes
            level += 1
            if not (half[0] > res[0] or half[1] > res[1] or half[2] > res[2]) or n_keep == 0:
                break

            # The kept children become the next level's parents.
            par.reserve(n_keep, cursor)
            P = 0
            cursor = 0
            for c in range(n_child):
                if ub[c] < 0:
                    continue
                for a in range(3):
                    par.idx[P, a] = kid.idx[c, a]
                par.base[P] = kid.base[c]
                par.hash[P] = kid.hash[c]
                par.start[P] = cursor
                for q in range(kid.start[c], kid.start[c + 1]):
                    par.row[cursor] = kid.row[q]
                    cursor += 1
                P += 1
            par.start[P] = cursor
            for a in range(3):
                fac[a] = 2 if half[a] > res[a] else 1
    finally:
        free(rw)
        free(t_lin)

    return best, bool(complete), ch_a[:n_cand].copy(), cv_a[:n_cand].copy(), cp_a[:n_cand].copy(), int(evaluated)
