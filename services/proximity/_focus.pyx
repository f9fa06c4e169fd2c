# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled focusing of :mod:`rfcompass.proximity.methods.multitrack`: the coherence of tag ``r`` at
point ``r`` with the antenna along a pass,

    c_r = |sum_m z[r, m] exp(1j k2 d_rm)| / norm_r,   d_rm = sqrt(|p_r - a_m|² + dz2),

in double precision one point at a time (:func:`_focused`: the objectives of the Nelder–Mead
refinements of a pass's pose and of a tag's position, and those searches themselves), and in
single precision over a grid (:func:`coherence_grid`); and the calibration's heading search
(:func:`best_shifts`).
"""

import numpy as np

from libc.math cimport cos, fabs, sin, sqrt, sqrtf


cdef inline double _focused(double px, double py, const double* ant, const double complex* z, Py_ssize_t n_m,
                            double k2, double dz2) noexcept nogil:
    """``|sum_m z[m] exp(1j k2 d_m)|``, ``d_m = sqrt(|p - ant[m]|² + dz2)``, ``ant`` (M, 2) row-major:
    the one loop every focusing here runs."""
    cdef Py_ssize_t m
    cdef double dx, dy, d, ph, re = 0.0, im = 0.0, c, sn
    cdef double complex zz
    for m in range(n_m):
        dx = px - ant[2 * m]
        dy = py - ant[2 * m + 1]
        d = sqrt(dx * dx + dy * dy + dz2)
        ph = k2 * d
        c = cos(ph)
        sn = sin(ph)
        zz = z[m]
        re = re + (c * zz.real - sn * zz.imag)
        im = im + (c * zz.imag + sn * zz.real)
    return sqrt(re * re + im * im)


def coherence_at(const double[:, ::1] ant, const double[:, ::1] points, const double complex[:, ::1] z,
                 const double[::1] norm, double k2, double dz2, double[::1] out):
    """Fill ``out[r]`` with the coherence of row ``r`` of ``z`` (R, M) focused at ``points[r]``,
    antenna at ``ant`` (M, 2)."""
    cdef Py_ssize_t r, n_m = ant.shape[0]
    if not (ant.shape[1] == 2 and points.shape[1] == 2 and z.shape[0] == points.shape[0] == norm.shape[0]
            == out.shape[0] and z.shape[1] == n_m and n_m > 0):
        raise ValueError("ant (M, 2), points (R, 2), z (R, M), norm and out (R,), M >= 1")
    with nogil:
        for r in range(points.shape[0]):
            out[r] = _focused(points[r, 0], points[r, 1], &ant[0, 0], &z[r, 0], n_m, k2, dz2) / norm[r]


ctypedef double (*objective)(const double* x, void* ctx) noexcept nogil


cdef struct PoseProblem:
    const double* s
    const double* points
    const double complex* z
    const double* norm
    const double* w
    double* buf  # per reference
    double* ant  # the antenna at the pose being evaluated (M, 2)
    Py_ssize_t n_m
    Py_ssize_t n_r
    double k2
    double dz2


cdef void _pose_fill(const double* x, PoseProblem* p) noexcept nogil:
    """``p.buf[r]``: the coherence of reference ``r`` with the antenna along the pass at the track
    pose ``x`` (heading, origin x, origin y): ``origin + s_m (cos, sin)(heading)``."""
    cdef Py_ssize_t r, m
    cdef double c0 = cos(x[0]), s0 = sin(x[0])
    for m in range(p.n_m):
        p.ant[2 * m] = x[1] + p.s[m] * c0
        p.ant[2 * m + 1] = x[2] + p.s[m] * s0
    for r in range(p.n_r):
        p.buf[r] = _focused(p.points[2 * r], p.points[2 * r + 1], p.ant, p.z + r * p.n_m, p.n_m, p.k2,
                            p.dz2) / p.norm[r]


cdef double _neg_pose(const double* x, void* ctx) noexcept nogil:
    """Minus the weighted coherence of the references at the track pose ``x``, summed in order."""
    cdef PoseProblem* p = <PoseProblem*> ctx
    cdef Py_ssize_t r
    cdef double acc = 0.0
    _pose_fill(x, p)
    for r in range(p.n_r):
        acc = acc + p.buf[r] * p.w[r]
    return -acc


cdef int _pose_problem(PoseProblem* p, const double[::1] s, const double[:, ::1] points,
                       const double complex[:, ::1] z, const double[::1] norm, double k2, double dz2,
                       double[::1] buf, double[::1] ant) except -1:
    if not (points.shape[1] == 2 and z.shape[0] == points.shape[0] == norm.shape[0] == buf.shape[0]
            and z.shape[1] == s.shape[0] and ant.shape[0] == 2 * s.shape[0] and points.shape[0] > 0
            and s.shape[0] > 0):
        raise ValueError("points (R, 2), z (R, M), norm and the output (R,) for s (M,), R, M >= 1")
    p.s = &s[0]
    p.points = &points[0, 0]
    p.z = &z[0, 0]
    p.norm = &norm[0]
    p.buf = &buf[0]
    p.ant = &ant[0]
    p.n_m = s.shape[0]
    p.n_r = points.shape[0]
    p.k2 = k2
    p.dz2 = dz2
    return 0


def pose_coherence(double theta, double ox, double oy, const double[::1] s, const double[:, ::1] points,
                   const double complex[:, ::1] z, const double[::1] norm, double k2, double dz2, double[::1] out):
    """:func:`coherence_at` with the antenna along a straight pass of heading ``theta`` from
    ``(ox, oy)``: ``a_m = (ox + s_m cos theta, oy + s_m sin theta)`` — the calibration's
    objective, without building the antenna array in numpy on every evaluation."""
    cdef PoseProblem p
    cdef double x[3]
    cdef double[::1] ant = np.empty(2 * s.shape[0])
    x[0], x[1], x[2] = theta, ox, oy
    _pose_problem(&p, s, points, z, norm, k2, dz2, out, ant)
    with nogil:
        _pose_fill(x, &p)


cdef struct FocusProblem:
    const double* ant  # every pass's antenna positions, one pass after the other (sum M_i, 2)
    const double complex* z  # the tag's samples in each pass, in the same order (sum M_i)
    const double* norm  # per pass
    const Py_ssize_t* start  # pass i's samples are start[i] .. start[i + 1] - 1
    const double* k2  # per pass
    const double* dz2  # per pass
    Py_ssize_t n_pass


cdef double _neg_focus(const double* x, void* ctx) noexcept nogil:
    """Minus the tag's coherence at ``x`` summed over its passes, in order."""
    cdef FocusProblem* p = <FocusProblem*> ctx
    cdef Py_ssize_t i, lo
    cdef double acc = 0.0
    for i in range(p.n_pass):
        lo = p.start[i]
        acc = acc + _focused(x[0], x[1], p.ant + 2 * lo, p.z + lo, p.start[i + 1] - lo, p.k2[i],
                             p.dz2[i]) / p.norm[i]
    return -acc


cdef enum:
    NMAX = 3  # dimensions of the simplex searches here (a pose: 3; a position: 2)


cdef inline void _put(double* dst, const double* src, int n) noexcept nogil:
    cdef int j
    for j in range(n):
        dst[j] = src[j]


cdef void _sort(double sim[NMAX + 1][NMAX], double* fsim, int n) noexcept nogil:
    """The ``n + 1`` vertices by their values, ascending; stable (insertion), as numpy's sort of so
    few."""
    cdef int i, j
    cdef double f
    cdef double v[NMAX]
    for i in range(1, n + 1):
        f = fsim[i]
        _put(v, sim[i], n)
        j = i - 1
        while j >= 0 and fsim[j] > f:
            fsim[j + 1] = fsim[j]
            _put(sim[j + 1], sim[j], n)
            j -= 1
        fsim[j + 1] = f
        _put(sim[j + 1], v, n)


cdef int _nelder_mead(objective f, void* ctx, int n, const double* x0, double step, double xatol, double fatol,
                      int maxiter, double* x_out) noexcept nogil:
    """scipy's ``minimize(method="Nelder-Mead")`` step for step (not adaptive: reflection 1,
    expansion 2, contraction 0.5, shrink 0.5; stop when the simplex lies within ``xatol`` and its
    values within ``fatol`` of the best vertex, or after ``maxiter`` iterations; no evaluation
    limit) from the simplex ``x0``, ``x0 + step e_k``. The best vertex → ``x_out``; → evaluations."""
    cdef double sim[NMAX + 1][NMAX]
    cdef double fsim[NMAX + 1]
    cdef double xbar[NMAX]
    cdef double xr[NMAX]
    cdef double xe[NMAX]
    cdef double xc[NMAX]
    cdef double fxr, fxe, fxc, dev, fdev
    cdef int k, j, iterations = 1, evals = 0, doshrink
    for k in range(n + 1):
        for j in range(n):
            sim[k][j] = x0[j]
        if k > 0:
            sim[k][k - 1] = x0[k - 1] + step
    for k in range(n + 1):
        fsim[k] = f(sim[k], ctx)
        evals += 1
    _sort(sim, fsim, n)
    while iterations < maxiter:
        dev = 0.0
        fdev = 0.0
        for k in range(1, n + 1):
            for j in range(n):
                dev = max(dev, fabs(sim[k][j] - sim[0][j]))
            fdev = max(fdev, fabs(fsim[0] - fsim[k]))
        if dev <= xatol and fdev <= fatol:
            break
        for j in range(n):
            xbar[j] = sim[0][j]
            for k in range(1, n):  # numpy's add.reduce over the first n vertices, in order
                xbar[j] = xbar[j] + sim[k][j]
            xbar[j] = xbar[j] / n
            xr[j] = 2.0 * xbar[j] - 1.0 * sim[n][j]
        fxr = f(xr, ctx)
        evals += 1
        doshrink = 0
        if fxr < fsim[0]:
            for j in range(n):
                xe[j] = 3.0 * xbar[j] - 2.0 * sim[n][j]
            fxe = f(xe, ctx)
            evals += 1
            if fxe < fxr:
                _put(sim[n], xe, n)
                fsim[n] = fxe
            else:
                _put(sim[n], xr, n)
                fsim[n] = fxr
        elif fxr < fsim[n - 1]:
            _put(sim[n], xr, n)
            fsim[n] = fxr
        else:
            if fxr < fsim[n]:
                for j in range(n):
                    xc[j] = 1.5 * xbar[j] - 0.5 * sim[n][j]
                fxc = f(xc, ctx)
                evals += 1
                if fxc <= fxr:
                    _put(sim[n], xc, n)
                    fsim[n] = fxc
                else:
                    doshrink = 1
            else:
                for j in range(n):
                    xc[j] = 0.5 * xbar[j] + 0.5 * sim[n][j]
                fxc = f(xc, ctx)
                evals += 1
                if fxc < fsim[n]:
                    _put(sim[n], xc, n)
                    fsim[n] = fxc
                else:
                    doshrink = 1
            if doshrink:
                for k in range(1, n + 1):
                    for j in range(n):
                        sim[k][j] = sim[0][j] + 0.5 * (sim[k][j] - sim[0][j])
                    fsim[k] = f(sim[k], ctx)
                    evals += 1
        iterations += 1
        _sort(sim, fsim, n)
    _put(x_out, sim[0], n)
    return evals


def refine_pose(double[::1] x0, double step, const double[::1] s, const double[:, ::1] points,
                const double complex[:, ::1] z, const double[::1] norm, const double[::1] w, double k2, double dz2,
                double xatol, double fatol, int maxiter, double[::1] x_out):
    """Nelder–Mead (:func:`_nelder_mead`) on minus the weighted coherence of the references
    ``points`` (their samples ``z``, norms, weights ``w``) at a track pose (heading, origin x,
    origin y), the antenna at ``origin + s_m (cos, sin)(heading)``. The best pose → ``x_out``;
    → evaluations."""
    cdef PoseProblem p
    cdef double[::1] buf = np.empty(points.shape[0])
    cdef double[::1] ant = np.empty(2 * s.shape[0])
    cdef int evals
    if w.shape[0] != points.shape[0] or x0.shape[0] != 3 or x_out.shape[0] != 3:
        raise ValueError("w has one weight a reference; x0 and x_out are poses (3,)")
    _pose_problem(&p, s, points, z, norm, k2, dz2, buf, ant)
    p.w = &w[0]
    with nogil:
        evals = _nelder_mead(_neg_pose, &p, 3, &x0[0], step, xatol, fatol, maxiter, &x_out[0])
    return evals


cdef int _focus_problem(FocusProblem* p, const double[:, ::1] ant, const double complex[::1] z,
                        const double[::1] norm, const Py_ssize_t[::1] start, const double[::1] k2,
                        const double[::1] dz2) except -1:
    cdef Py_ssize_t n = norm.shape[0]
    if (start.shape[0] != n + 1 or k2.shape[0] != n or dz2.shape[0] != n or ant.shape[0] != z.shape[0]
            or start[0] != 0 or start[n] != ant.shape[0] or n == 0):
        raise ValueError("start runs from 0 to the rows of ant and z (which match), one more entry than "
                         "norm, k2 and dz2 (one per pass, at least one)")
    for i in range(n):
        if start[i + 1] < start[i]:
            raise ValueError("start must not decrease")
    p.ant = &ant[0, 0]
    p.z = &z[0]
    p.norm = &norm[0]
    p.start = &start[0]
    p.n_pass = n
    p.k2 = &k2[0]
    p.dz2 = &dz2[0]
    return 0


def refine_focus(double[::1] x0, double step, const double[:, ::1] ant, const double complex[::1] z,
                 const double[::1] norm, const Py_ssize_t[::1] start, const double[::1] k2, const double[::1] dz2,
                 double xatol, double fatol, int maxiter, double[::1] x_out):
    """Nelder–Mead (:func:`_nelder_mead`) on minus a tag's coherence summed over its passes, at a
    position: pass ``i``'s antenna positions and samples are rows ``start[i]`` to ``start[i + 1] - 1``
    of ``ant`` and ``z``, its norm, wavenumber and squared height ``norm[i]``, ``k2[i]``, ``dz2[i]``.
    The best position → ``x_out``; → evaluations."""
    cdef FocusProblem p
    cdef int evals
    if x0.shape[0] != 2 or x_out.shape[0] != 2:
        raise ValueError("x0 and x_out are positions (2,)")
    _focus_problem(&p, ant, z, norm, start, k2, dz2)
    with nogil:
        evals = _nelder_mead(_neg_focus, &p, 2, &x0[0], step, xatol, fatol, maxiter, &x_out[0])
    return evals


def neg_focus(double[::1] x, const double[:, ::1] ant, const double complex[::1] z, const double[::1] norm,
              const Py_ssize_t[::1] start, const double[::1] k2, const double[::1] dz2):
    """The objective of :func:`refine_focus` at ``x``."""
    cdef FocusProblem p
    _focus_problem(&p, ant, z, norm, start, k2, dz2)
    return _neg_focus(&x[0], &p)


cdef extern from "stdlib.h" nogil:
    void* malloc(size_t n)
    void free(void* p)

cdef enum:
    BLOCK = 256


def coherence_grid(const float[:, ::1] ant, const float[:, ::1] points, const float[:, ::1] zr,
                   const float[:, ::1] zi, float k2, float dz2, float[:, ::1] out):
    """``out[p, r] = |sum_m z[r, m] exp(1j k2 d_pm)|`` (not normalised), ``d_pm = sqrt(|points[p] -
    ant[m]|² + dz2)``: the focused image of ``R`` tags over ``P`` points in single precision — what
    ``abs((cos(k2 d) + 1j sin(k2 d)) @ z.T)`` computes in numpy, without the (P, M) steering arrays.
    Points a block at a time, so that the loops over them vectorise. Sine and cosine: the phase
    reduced by pi/2 in three parts (Cody & Waite; exact for the quadrant counts here, below 2**16),
    then the single-precision polynomials of Cephes' ``sinf``/``cosf`` on [-pi/4, pi/4] (error
    below 1e-7 against the reduced phase; the phase itself is single precision, as numpy's was)."""
    cdef Py_ssize_t n_p = points.shape[0], n_m = ant.shape[0], n_r = zr.shape[0]
    cdef Py_ssize_t lo, hi, nb, b, m, r
    cdef float ax, ay, zre, zim, x, y, ph, rr, r2, sr, cr, sw, qs, qc, cc, ss, fj
    cdef int j
    # single-precision constants (a C double literal would promote the loops to double)
    cdef float one = 1.0, two = 2.0, half = 0.5, two_over_pi = 0.636619772367581343
    cdef float p1 = 1.5703125, p2 = 4.837512969970703125e-4, p3 = 7.54978995489188216e-8
    cdef float s1 = -1.6666654611e-1, s2 = 8.3321608736e-3, s3 = -1.9515295891e-4
    cdef float c1 = 4.166664568298827e-2, c2 = -1.388731625493765e-3, c3 = 2.443315711809948e-5
    cdef float* px
    cdef float* py
    cdef float* cb
    cdef float* sb
    cdef float* re
    cdef float* im
    cdef float* rrow
    cdef float* irow
    if not (ant.shape[1] == 2 and points.shape[1] == 2 and zr.shape[0] == zi.shape[0] == out.shape[1]
            and zr.shape[1] == zi.shape[1] == n_m and out.shape[0] == n_p):
        raise ValueError("ant (M, 2), points (P, 2), zr and zi (R, M), out (P, R)")
    px = <float*> malloc(BLOCK * sizeof(float))
    py = <float*> malloc(BLOCK * sizeof(float))
    cb = <float*> malloc(BLOCK * sizeof(float))
    sb = <float*> malloc(BLOCK * sizeof(float))
    re = <float*> malloc(n_r * BLOCK * sizeof(float) + 1)
    im = <float*> malloc(n_r * BLOCK * sizeof(float) + 1)
    if not (px and py and cb and sb and re and im):
        _free6(px, py, cb, sb, re, im)
        raise MemoryError()
    with nogil:
        lo = 0
        while lo < n_p:
            hi = min(lo + BLOCK, n_p)
            nb = hi - lo
            for b in range(nb):
                px[b] = points[lo + b, 0]
                py[b] = points[lo + b, 1]
            for b in range(n_r * BLOCK):
                re[b] = 0.0
                im[b] = 0.0
            for m in range(n_m):
                ax = ant[m, 0]
                ay = ant[m, 1]
                for b in range(nb):
                    x = px[b] - ax
                    y = py[b] - ay
                    ph = k2 * sqrtf(x * x + y * y + dz2)
                    j = <int> (ph * two_over_pi + half)  # the phase is positive: truncation rounds
                    fj = <float> j
                    rr = ((ph - fj * p1) - fj * p2) - fj * p3
                    r2 = rr * rr
                    sr = rr + rr * r2 * (s1 + r2 * (s2 + r2 * s3))
                    cr = one - half * r2 + r2 * r2 * (c1 + r2 * (c2 + r2 * c3))
                    sw = <float> (j & 1)  # odd quadrants swap sine and cosine
                    qs = one - two * <float> ((j >> 1) & 1)
                    qc = one - two * <float> (((j + 1) >> 1) & 1)
                    cb[b] = qc * (cr + sw * (sr - cr))
                    sb[b] = qs * (sr + sw * (cr - sr))
                for r in range(n_r):
                    zre = zr[r, m]
                    zim = zi[r, m]
                    rrow = re + r * BLOCK
                    irow = im + r * BLOCK
                    for b in range(nb):
                        cc = cb[b]
                        ss = sb[b]
                        rrow[b] = rrow[b] + (cc * zre - ss * zim)
                        irow[b] = irow[b] + (cc * zim + ss * zre)
            for r in range(n_r):
                rrow = re + r * BLOCK
                irow = im + r * BLOCK
                for b in range(nb):
                    out[lo + b, r] = sqrtf(rrow[b] * rrow[b] + irow[b] * irow[b])
            lo = hi
    _free6(px, py, cb, sb, re, im)


cdef void _free6(float* a, float* b, float* c, float* d, float* e, float* f) noexcept nogil:
    free(a)
    free(b)
    free(c)
    free(d)
    free(e)
    free(f)


def best_shifts(const float[:, :, ::1] img, const long[:, ::1] a, const long[:, ::1] b, Py_ssize_t pad,
                Py_ssize_t ns, Py_ssize_t nr, long[::1] best, float[::1] top):
    """The best cell of the layout's summed image for every row ``h`` of the shifts ``a``, ``b``
    (H, J; the calibration's headings): ``score[i, k] = sum_j img[j, pad + a[h, j] + i, pad + b[h, j]
    + k]`` over ``i < ns``, ``k < nr``, summed over ``j`` in order from 0 in single precision (as
    numpy's ``score += img[j, ...]``) a row of cells at a time, so that the sums vectorise. The flat
    index ``i * nr + k`` of its first maximum → ``best[h]``, the score → ``top[h]``."""
    cdef Py_ssize_t h, i, k, j, n_j = img.shape[0]
    cdef float t
    cdef long bi
    cdef float[::1] row = np.empty(nr, np.float32)
    cdef const float* src
    if a.shape[0] != b.shape[0] or a.shape[1] != n_j or b.shape[1] != n_j or best.shape[0] != a.shape[0] \
            or top.shape[0] != a.shape[0]:
        raise ValueError("a and b are (H, J) for an image of J layers; best and top have H entries")
    for h in range(a.shape[0]):
        for j in range(n_j):
            if (pad + a[h, j] < 0 or pad + a[h, j] + ns > img.shape[1] or pad + b[h, j] < 0
                    or pad + b[h, j] + nr > img.shape[2]):
                raise ValueError("a shift leaves the padded image")
    with nogil:
        for h in range(a.shape[0]):
            t = -1.0e30
            bi = 0
            for i in range(ns):
                for k in range(nr):
                    row[k] = 0.0
                for j in range(n_j):
                    src = &img[j, pad + a[h, j] + i, pad + b[h, j]]
                    for k in range(nr):
                        row[k] = row[k] + src[k]
                for k in range(nr):
                    if row[k] > t:
                        t = row[k]
                        bi = i * nr + k
            best[h] = bi
            top[h] = t
