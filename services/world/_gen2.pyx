# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled loop of the Gen2 inventory rounds (:func:`rfcompass.world.gen2.inventory`).

The rounds are sequential (each round's Q comes from the last one's slots) and small (a handful
of tags, 2**Q slots): numpy paid a dozen calls per round. This is the same loop, decision for
decision and draw for draw: each round still draws its tags' slots with one ``rng.random(n)``.
"""

import numpy as np

from libc.math cimport INFINITY, ceil, rint


def rounds(const unsigned char[:, ::1] powered, const double[:, ::1] p_lin, double dt, double duration,
           double t_empty, double t_collision, double t_read, double t_query_extra,
           rng, double q_start, double c, double capture):
    """The reads of the inventory rounds over a pass, in the order they were made per round.

    Returns
    -------
    t, who : ndarray, shape (R,)
        End of each read's slot (seconds) and the tag read; not yet sorted nor cut at ``duration``.
    """
    cdef Py_ssize_t n = powered.shape[0], n_grid = powered.shape[1]
    cdef Py_ssize_t i, j, g, k, cnt, n_tags, n_slots, n_out = 0
    # every read occupies a slot of at least t_read: this many fit before the pass ends, and the
    # last round (at most one read per tag) or the last lone-tag run (one step) may run over it
    cdef Py_ssize_t cap = <Py_ssize_t>(duration / t_read) + 2 * n + 4
    cdef Py_ssize_t[::1] tags = np.empty(max(n, 1), np.intp)
    cdef long long[::1] slot = np.empty(max(n, 1), np.int64)
    cdef unsigned char[::1] alone = np.empty(max(n, 1), np.uint8)
    # per grid cell: the next cell with a tag powered, and the next cell whose powered set differs
    cdef Py_ssize_t[::1] next_any = np.empty(n_grid + 1, np.intp)
    cdef Py_ssize_t[::1] next_change = np.empty(n_grid + 1, np.intp)
    next_any[n_grid] = -1
    next_change[n_grid] = n_grid
    for g in range(n_grid - 1, -1, -1):
        next_any[g] = next_any[g + 1]
        for i in range(n):
            if powered[i, g]:
                next_any[g] = g
                break
        next_change[g] = n_grid
        if g + 1 < n_grid:
            for i in range(n):
                if powered[i, g + 1] != powered[i, g]:
                    next_change[g] = g + 1
                    break
            else:
                next_change[g] = next_change[g + 1]
    out_t_arr = np.empty(cap)
    out_who_arr = np.empty(cap, np.intp)
    cdef double[::1] out_t = out_t_arr
    cdef Py_ssize_t[::1] out_who = out_who_arr
    cdef double t = 0.0, qfp = q_start, until, step, s, end = 0.0, dur, cum
    cdef long long[::1] count
    cdef unsigned char[::1] got
    cdef double[::1] draw
    cdef int q
    cdef Py_ssize_t n_read, n_empty, m
    count_arr = np.zeros(1 << 15, np.int64)
    got_arr = np.zeros(1 << 15, np.uint8)
    count = count_arr
    got = got_arr
    while t < duration:
        g = <Py_ssize_t>(t / dt)
        if g > n_grid - 1:
            g = n_grid - 1
        n_tags = 0
        for i in range(n):
            if powered[i, g]:
                tags[n_tags] = i
                n_tags += 1
        if n_tags == 0:
            # nobody answers: the reader's Q falls to 0 and it keeps querying until a tag wakes
            k = next_any[g]
            if k < 0:
                break
            qfp = 0.0
            s = t + t_query_extra + t_empty
            t = s if s > k * dt else k * dt
            continue
        q = <int>rint(qfp)
        if n_tags == 1 and q == 0:
            # one tag, one slot per round: every round reads it, until the powered set changes
            until = next_change[g] * dt
            if duration < until:
                until = duration
            step = t_query_extra + t_read
            cnt = <Py_ssize_t>ceil((until - t) / step)
            if cnt < 1:
                cnt = 1
            if n_out + cnt > cap:
                raise RuntimeError("inventory: more reads than slots fit in the pass")
            for j in range(1, cnt + 1):
                out_t[n_out] = t + step * j
                out_who[n_out] = tags[0]
                n_out += 1
            t = out_t[n_out - 1]
            continue
        n_slots = 1 << q
        draw = rng.random(n_tags)
        for i in range(n_tags):
            slot[i] = <long long>(draw[i] * n_slots)
        for m in range(n_slots):
            count[m] = 0
            got[m] = 0
        for i in range(n_tags):
            count[slot[i]] += 1
        for i in range(n_tags):
            alone[i] = count[slot[i]] == 1
        if capture < INFINITY:
            for i in range(n_tags):
                if alone[i] or count[slot[i]] == 1:
                    continue
                s = 0.0
                for j in range(n_tags):
                    if slot[j] == slot[i]:
                        s = s + p_lin[tags[j], g]
                # captured: this much above the others in its slot
                if p_lin[tags[i], g] >= capture * (s - p_lin[tags[i], g]):
                    alone[i] = 1
        for i in range(n_tags):
            if alone[i]:
                got[slot[i]] = 1
        if n_out + n_tags > cap:
            raise RuntimeError("inventory: more reads than slots fit in the pass")
        n_read = 0
        n_empty = 0
        cum = 0.0
        for m in range(n_slots):
            if got[m]:
                dur = t_read
                n_read += 1
            elif count[m] == 0:
                dur = t_empty
                n_empty += 1
            else:
                dur = t_collision
            if m == 0:
                dur = dur + t_query_extra
            cum = cum + dur
            end = t + cum
            if got[m]:
                # the read ends with its slot; tags in the order they were listed
                for i in range(n_tags):
                    if alone[i] and slot[i] == m:
                        out_t[n_out] = end
                        out_who[n_out] = tags[i]
                        n_out += 1
        s = qfp + c * ((n_slots - n_read - n_empty) - n_empty)
        qfp = 15.0 if s > 15.0 else (0.0 if s < 0.0 else s)
        t = end
    return out_t_arr[:n_out].copy(), out_who_arr[:n_out].copy()
