# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled kernels of :mod:`rfcompass.localization.polygon`: clipping a convex polygon by a
sequence of half-planes, and the θ slices of the region (:func:`rfcompass.localization.region.solve_region`).

Each clip depends on the polygon the previous one left, a chain numpy cannot vectorise; the
arithmetic is the Python version's, operation for operation, so the results are the same floats.
"""

import numpy as np

from libc.math cimport acos, atan2, copysign, cos, fabs, fmod, hypot, sin
from libc.stdlib cimport free, malloc

cdef double EPS = 1e-12


cdef Py_ssize_t _clip(const double* px, const double* py, Py_ssize_t n, double nx, double ny, double h,
                      double* ox, double* oy) noexcept nogil:
    """Sutherland–Hodgman clip of (px, py)[:n] by nx·x + ny·y ≤ h into (ox, oy); returns the new
    vertex count (0 when fewer than 3 remain), or -1 when no vertex was cut (the polygon stands)."""
    cdef double tol = EPS * (fabs(nx) + fabs(ny))
    cdef double qx, qy, dq, t, ppx, ppy, dp
    cdef Py_ssize_t i, m = 0
    cdef bint changed = False
    if n == 0:
        return 0
    h += tol
    ppx = px[n - 1]
    ppy = py[n - 1]
    dp = nx * ppx + ny * ppy - h
    for i in range(n):
        qx = px[i]
        qy = py[i]
        dq = nx * qx + ny * qy - h
        if dq <= 0.0:
            if dp > 0.0:
                t = dp / (dp - dq)
                ox[m] = ppx + t * (qx - ppx)
                oy[m] = ppy + t * (qy - ppy)
                m += 1
            ox[m] = qx
            oy[m] = qy
            m += 1
        else:
            changed = True
            if dp <= 0.0:
                t = dp / (dp - dq)
                ox[m] = ppx + t * (qx - ppx)
                oy[m] = ppy + t * (qy - ppy)
                m += 1
        ppx = qx
        ppy = qy
        dp = dq
    if not changed:
        return -1
    return m if m >= 3 else 0


cdef Py_ssize_t _clip_chain(double* px, double* py, Py_ssize_t n, const double* planes, Py_ssize_t n_planes,
                            double dx, double dy, double* wx, double* wy, Py_ssize_t cap) noexcept nogil:
    """Clip (px, py)[:n] in place by planes (n_planes × (nx, ny, h)), each shifted by (dx, dy);
    (wx, wy) is scratch, every buffer ``cap`` long. Returns the vertex count (0 once empty), or
    -2 if a clip could outgrow the buffers (a clip at most doubles the vertices; a convex polygon
    gains at most one, so the callers' first size suffices unless rounding bent one)."""
    cdef Py_ssize_t k, m, i
    cdef double nx, ny
    for k in range(n_planes):
        if n == 0:
            return 0
        if 2 * n > cap:
            return -2
        nx = planes[3 * k]
        ny = planes[3 * k + 1]
        m = _clip(px, py, n, nx, ny, planes[3 * k + 2] - nx * dx - ny * dy, wx, wy)
        if m < 0:
            continue
        for i in range(m):
            px[i] = wx[i]
            py[i] = wy[i]
        n = m
    return n


cdef object _as_planes(planes):
    arr = np.ascontiguousarray(planes, dtype=np.float64)
    if arr.size == 0:
        return np.empty((0, 3))
    return arr.reshape(-1, 3)


def clip_many(list poly, planes, double dx=0.0, double dy=0.0):
    """Clip a convex polygon by half-planes ``(nx, ny, h)``, each shifted by (dx, dy):
    nx·(x + dx) + ny·(y + dy) ≤ h. Returns [] as soon as the polygon is empty.

    ``poly`` is a list of (x, y); ``planes`` an (n, 3) array or a sequence of triples.
    """
    if not poly:
        return poly
    cdef double[:, ::1] pl = _as_planes(planes)
    cdef Py_ssize_t n = len(poly), n_planes = pl.shape[0], cap = 2 * (n + n_planes) + 8, i, m
    if n_planes == 0:
        return poly
    cdef double* buf
    cdef double* px
    cdef double* py
    while True:
        buf = <double*>malloc(4 * cap * sizeof(double))
        if buf == NULL:
            raise MemoryError()
        px = buf
        py = buf + cap
        try:
            for i in range(n):
                px[i], py[i] = poly[i]
            m = _clip_chain(px, py, n, &pl[0, 0], n_planes, dx, dy, buf + 2 * cap, buf + 3 * cap, cap)
            if m == -2:
                cap *= 4
                continue
            if m == n and _same(px, py, poly):
                return poly
            return [(px[i], py[i]) for i in range(m)]
        finally:
            free(buf)


cdef bint _same(const double* px, const double* py, list poly):
    cdef Py_ssize_t i
    for i in range(len(poly)):
        if px[i] != poly[i][0] or py[i] != poly[i][1]:
            return False
    return True


cdef void _moments(const double* px, const double* py, Py_ssize_t n, double* out) noexcept nogil:
    """Area, ∫x, ∫y, ∫x², ∫y², ∫xy of a polygon (shoelace), as polygon.moments."""
    cdef double a = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0, ax, ay, qx, qy, c
    cdef Py_ssize_t i
    ax = px[n - 1]
    ay = py[n - 1]
    for i in range(n):
        qx = px[i]
        qy = py[i]
        c = ax * qy - qx * ay
        a += c
        sx += c * (ax + qx)
        sy += c * (ay + qy)
        sxx += c * (ax * ax + ax * qx + qx * qx)
        syy += c * (ay * ay + ay * qy + qy * qy)
        sxy += c * (ax * qy + 2.0 * ax * ay + 2.0 * qx * qy + qx * ay)
        ax = qx
        ay = qy
    out[0] = a / 2.0
    out[1] = sx / 6.0
    out[2] = sy / 6.0
    out[3] = sxx / 12.0
    out[4] = syy / 12.0
    out[5] = sxy / 24.0


def slice_moments(list Q0, list later, u, C, thetas):
    """Moments and bounding box of each θ slice of the region.

    The slice at θ is (Q0 − R(θ)u₀) clipped by every later tag's polygon edges shifted by
    R(θ)u_k (``later[k-1]``: that polygon's edges as (nx, ny, h)), then by the centre bounds C.

    Parameters
    ----------
    Q0 : list of (x, y), the first part tag's polygon.
    later : list of (E_k, 3) edges, one per later part tag.
    u : (K, 2) part tags in the part frame.
    C : (Bc, 3) centre bounds (nx, ny, h).
    thetas : (T,) orientations, radians.

    Returns
    -------
    moments : (T, 6) area, ∫x, ∫y, ∫x², ∫y², ∫xy of each slice (zeros when empty).
    bbox : (T, 4) xmin, xmax, ymin, ymax of each slice (zeros when empty).
    """
    cdef double[:, ::1] uu = np.ascontiguousarray(u, dtype=np.float64).reshape(-1, 2)
    cdef double[:, ::1] cc = _as_planes(C)
    cdef double[::1] th = np.ascontiguousarray(thetas, dtype=np.float64)
    edges = [_as_planes(e) for e in later]
    cdef Py_ssize_t K = len(edges), T = th.shape[0], n0 = len(Q0), total = cc.shape[0], k
    for e in edges:
        total += e.shape[0]
    moments = np.zeros((T, 6))
    bbox = np.zeros((T, 4))
    cdef double** eptr = <double**>malloc((K + 1) * sizeof(double*))
    cdef Py_ssize_t* ecount = <Py_ssize_t*>malloc((K + 1) * sizeof(Py_ssize_t))
    cdef double[:, ::1] ek
    cdef Py_ssize_t cap = 2 * (n0 + total) + 8
    if eptr == NULL or ecount == NULL:
        free(eptr)
        free(ecount)
        raise MemoryError()
    try:
        for k in range(K):
            ecount[k] = edges[k].shape[0]
            eptr[k] = NULL
            if ecount[k]:
                ek = edges[k]
                eptr[k] = &ek[0, 0]
        while not _slices(Q0, eptr, ecount, K, uu, cc, th, moments, bbox, cap):
            cap *= 4
        return moments, bbox
    finally:
        free(eptr)
        free(ecount)


cdef bint _slices(list Q0, double** eptr, Py_ssize_t* ecount, Py_ssize_t K, const double[:, ::1] uu,
                  const double[:, ::1] cc, const double[::1] th, double[:, ::1] mo, double[:, ::1] bb,
                  Py_ssize_t cap) except? False:
    """The loop of :func:`slice_moments` with buffers ``cap`` long; False if they were too short."""
    cdef double* buf = <double*>malloc(6 * cap * sizeof(double))
    if buf == NULL:
        raise MemoryError()
    cdef double* qx = buf
    cdef double* qy = buf + cap
    cdef double* px = buf + 2 * cap
    cdef double* py = buf + 3 * cap
    cdef double c, s, ux, uy, dx, dy, xmin, xmax, ymin, ymax
    cdef Py_ssize_t n0 = len(Q0), T = th.shape[0], i, k, t, n
    try:
        for i in range(n0):
            qx[i], qy[i] = Q0[i]
        for t in range(T):
            c = cos(th[t])
            s = sin(th[t])
            ux = uu[0, 0]
            uy = uu[0, 1]
            dx = -(c * ux - s * uy)
            dy = -(s * ux + c * uy)
            for i in range(n0):
                px[i] = qx[i] + dx
                py[i] = qy[i] + dy
            n = n0
            for k in range(K):
                if n <= 0:
                    break
                ux = uu[k + 1, 0]
                uy = uu[k + 1, 1]
                if ecount[k]:
                    n = _clip_chain(px, py, n, eptr[k], ecount[k], c * ux - s * uy, s * ux + c * uy,
                                    buf + 4 * cap, buf + 5 * cap, cap)
            if n > 0 and cc.shape[0]:
                n = _clip_chain(px, py, n, &cc[0, 0], cc.shape[0], 0.0, 0.0, buf + 4 * cap, buf + 5 * cap, cap)
            if n == -2:
                return False
            mo[t, :] = 0.0
            bb[t, :] = 0.0
            if n > 0:
                _moments(px, py, n, &mo[t, 0])
                xmin = xmax = px[0]
                ymin = ymax = py[0]
                for i in range(1, n):
                    xmin = min(xmin, px[i])
                    xmax = max(xmax, px[i])
                    ymin = min(ymin, py[i])
                    ymax = max(ymax, py[i])
                bb[t, 0] = xmin
                bb[t, 1] = xmax
                bb[t, 2] = ymin
                bb[t, 3] = ymax
        return True
    finally:
        free(buf)


cdef double TAU = 2.0 * 3.141592653589793
cdef double PI = 3.141592653589793


cdef inline double _pymod(double v, double w) noexcept nogil:
    """``v % w`` as Python computes it for floats (the sign of w)."""
    cdef double mod = fmod(v, w)
    if mod != 0.0:
        if (w < 0) != (mod < 0):
            mod += w
    else:
        mod = copysign(0.0, w)
    return mod


cdef Py_ssize_t _edges(list poly, double* ex, double* ey, double* eh) except -1:
    """Outward normal and offset of each edge of a counter-clockwise polygon, as polygon.edges."""
    cdef Py_ssize_t n = len(poly), i, m = 0
    cdef double px, py, qx, qy, nx, ny
    px, py = poly[n - 1]
    for i in range(n):
        qx, qy = poly[i]
        nx = qy - py
        ny = px - qx
        if fabs(nx) + fabs(ny) > EPS:
            ex[m] = nx
            ey[m] = ny
            eh[m] = nx * px + ny * py
            m += 1
        px = qx
        py = qy
    return m


def arcs_inside(list poly, double wx, double wy):
    """Angles θ for which R(θ)·(wx, wy) lies inside a convex polygon.

    Returns a list of intervals (lo, hi), hi > lo, or None when every θ qualifies.
    """
    cdef Py_ssize_t n = len(poly), m, i, j, n_cut = 0
    cdef double* buf = <double*>malloc((5 * n + 2) * sizeof(double))
    if buf == NULL:
        raise MemoryError()
    cdef double* ex = buf
    cdef double* ey = buf + n
    cdef double* eh = buf + 2 * n
    cdef double* cuts = buf + 3 * n
    cdef double rho = hypot(wx, wy), phi_w = atan2(wy, wx), dist, base, half, lo, hi, mid, qx, qy, key
    cdef bint ok
    out = []
    try:
        m = _edges(poly, ex, ey, eh)
        for i in range(m):
            dist = eh[i] / hypot(ex[i], ey[i])
            if dist < -rho:
                return []
            if dist < rho:
                base = atan2(ey[i], ex[i])
                half = acos(dist / rho)
                cuts[n_cut] = _pymod(base - half - phi_w + PI, TAU) - PI
                cuts[n_cut + 1] = _pymod(base + half - phi_w + PI, TAU) - PI
                n_cut += 2
        if n_cut == 0:
            return None
        for i in range(1, n_cut):  # insertion sort: a handful of cuts
            key = cuts[i]
            j = i - 1
            while j >= 0 and cuts[j] > key:
                cuts[j + 1] = cuts[j]
                j -= 1
            cuts[j + 1] = key
        cuts[n_cut] = cuts[0] + TAU
        for i in range(n_cut):
            lo = cuts[i]
            hi = cuts[i + 1]
            mid = 0.5 * (lo + hi) + phi_w
            qx = rho * cos(mid)
            qy = rho * sin(mid)
            ok = True
            for j in range(m):
                if not (ex[j] * qx + ey[j] * qy <= eh[j] + 1e-12 * (1.0 + fabs(eh[j]))):
                    ok = False
                    break
            if ok:
                out.append((lo, hi))
        return out
    finally:
        free(buf)


def minkowski_sum(list P, list Q):
    """Minkowski sum of two convex counter-clockwise polygons (merge of their edges by angle)."""
    cdef Py_ssize_t np_ = len(P), nq = len(Q), n = np_ + nq, i, j, k, kp, kq
    cdef double* buf = <double*>malloc(3 * n * sizeof(double))
    if buf == NULL:
        raise MemoryError()
    cdef double* vx = buf
    cdef double* vy = buf + n
    cdef double* ang = buf + 2 * n
    cdef double x, y, tx, ty, ta
    try:
        kp = _lowest(P)
        kq = _lowest(Q)
        for i in range(np_):
            j = (kp + i) % np_
            k = (kp + i + 1) % np_
            vx[i] = P[k][0] - P[j][0]
            vy[i] = P[k][1] - P[j][1]
        for i in range(nq):
            j = (kq + i) % nq
            k = (kq + i + 1) % nq
            vx[np_ + i] = Q[k][0] - Q[j][0]
            vy[np_ + i] = Q[k][1] - Q[j][1]
        for i in range(n):
            ang[i] = _pymod(atan2(vy[i], vx[i]), TAU)
        for i in range(1, n):  # stable insertion sort by angle, as list.sort
            ta, tx, ty = ang[i], vx[i], vy[i]
            j = i - 1
            while j >= 0 and ang[j] > ta:
                ang[j + 1], vx[j + 1], vy[j + 1] = ang[j], vx[j], vy[j]
                j -= 1
            ang[j + 1], vx[j + 1], vy[j + 1] = ta, tx, ty
        x = P[kp][0] + Q[kq][0]
        y = P[kp][1] + Q[kq][1]
        out = []
        for i in range(n):
            out.append((x, y))
            x = x + vx[i]
            y = y + vy[i]
        return out
    finally:
        free(buf)


cdef Py_ssize_t _lowest(list p) except -1:
    """Index of the vertex with the least (y, x)."""
    cdef Py_ssize_t k = 0, i
    for i in range(1, len(p)):
        if (p[i][1], p[i][0]) < (p[k][1], p[k][0]):
            k = i
    return k


cdef Py_ssize_t _load(list poly, double* px, double* py) except -1:
    """Copy a polygon's vertices into (px, py); returns their count."""
    cdef Py_ssize_t n = len(poly), i
    for i in range(n):
        px[i], py[i] = poly[i]
    return n


def fused_rows(const double[:, :, ::1] pR, const double[:, ::1] pP, const double[::1] c, const double[::1] s,
               const double[:, ::1] move2ref):
    """Rows of Eq. 6 for every (move t, part tag k, closer i, farther j), carried into the reference
    frame by Eq. 12: ``A`` (T, K, N, N, 4) and ``b`` (T, K, N, N).

    The arithmetic of :func:`rfcompass.localization.rows.eq6_rows` and ``eq12_fuse``, operation for
    operation (the same floats); ``c``, ``s`` are the cosine and sine of each move's θ (computed by
    the caller, so that they are numpy's).
    """
    cdef Py_ssize_t T = pR.shape[0], N = pR.shape[1], K = pP.shape[0], t, k, i, j
    A_arr = np.empty((T, K, N, N, 4))
    b_arr = np.empty((T, K, N, N))
    cdef double[:, :, :, :, ::1] A = A_arr
    cdef double[:, :, :, ::1] b = b_arr
    cdef double xi, yi, xj, yj, alpha, beta, u, v, a0, a1, a2, a3, bb, ct, st, mx, my, r0, r1
    for t in range(T):
        ct = c[t]
        st = s[t]
        mx = move2ref[t, 0]
        my = move2ref[t, 1]
        for k in range(K):
            u = pP[k, 0]
            v = pP[k, 1]
            for i in range(N):
                xi = pR[t, i, 0]
                yi = pR[t, i, 1]
                for j in range(N):
                    xj = pR[t, j, 0]
                    yj = pR[t, j, 1]
                    alpha = 2.0 * (xj - xi)
                    beta = 2.0 * (yj - yi)
                    a2 = alpha * u + beta * v
                    a3 = beta * u - alpha * v
                    bb = (xj * xj + yj * yj) - (xi * xi + yi * yi)
                    r0 = ct * alpha - st * beta
                    r1 = st * alpha + ct * beta
                    A[t, k, i, j, 0] = r0
                    A[t, k, i, j, 1] = r1
                    A[t, k, i, j, 2] = ct * a2 - st * a3
                    A[t, k, i, j, 3] = st * a2 + ct * a3
                    b[t, k, i, j] = bb + r0 * mx + r1 * my
    return A_arr, b_arr


def first_feasible(const double[:, :, :, ::1] ratio, const double[:, :, :, :, ::1] A, const double[:, :, :, ::1] b,
                   list start, thresholds, double min_area):
    """The first threshold at which every part tag's polygon is left non-empty, or -1.

    At threshold ``thr`` part tag k at move t is taken as closer to robot tag i than to j where
    ``ratio[t, k, i, j] <= thr``, leaving out the comparisons implied through a third robot tag
    (as :meth:`rfcompass.localization.rows.Layout.rows_of` does for measured proximity). Tag k's
    polygon is ``start[k]`` clipped by those rows in (t, i, j) order, as
    :func:`rfcompass.localization.region.tag_polygons` clips them; it counts as empty when its area
    is at most ``min_area``. So the answer is the first threshold at which ``tag_polygons`` would
    not return None, without building the rows of the thresholds before it.
    """
    cdef double[::1] thr = np.ascontiguousarray(thresholds, dtype=np.float64)
    cdef Py_ssize_t T = ratio.shape[0], K = ratio.shape[1], N = ratio.shape[2], n_thr = thr.shape[0]
    cdef Py_ssize_t q, k, t, i, j, l, n, cap, most = 0
    for k in range(K):
        most = max(most, len(start[k]))
    cap = 2 * (most + T * N * N) + 8
    cdef double* buf = <double*>malloc(4 * cap * sizeof(double))
    cdef char* E = <char*>malloc(N * N * sizeof(char))
    cdef double* px
    cdef double* py
    cdef double mo[6]
    cdef double plane[3]
    cdef double th
    cdef bint implied, empty
    if buf == NULL or E == NULL:
        free(buf)
        free(E)
        raise MemoryError()
    px = buf
    py = buf + cap
    try:
        for q in range(n_thr):
            th = thr[q]
            empty = False
            for k in range(K):
                n = _load(start[k], px, py)
                for t in range(T):
                    if n == 0:
                        break
                    for i in range(N):
                        for j in range(N):
                            E[i * N + j] = ratio[t, k, i, j] <= th
                    for i in range(N):
                        for j in range(N):
                            if not E[i * N + j]:
                                continue
                            implied = False
                            for l in range(N):
                                if E[i * N + l] and E[l * N + j]:
                                    implied = True
                                    break
                            if implied:
                                continue
                            plane[0] = A[t, k, i, j, 0]
                            plane[1] = A[t, k, i, j, 1]
                            plane[2] = b[t, k, i, j]
                            n = _clip_chain(px, py, n, plane, 1, 0.0, 0.0, buf + 2 * cap, buf + 3 * cap, cap)
                            if n == -2:
                                raise RuntimeError("first_feasible: a clip outgrew its buffer")
                            if n == 0:
                                break
                        if n == 0:
                            break
                if n <= 0:
                    empty = True
                else:
                    _moments(px, py, n, mo)
                    empty = mo[0] <= min_area
                if empty:
                    break
            if not empty:
                return q
        return -1
    finally:
        free(buf)
        free(E)


def proximity_ratios(const double[:, :, ::1] measure):
    """``m(k, i) / m(k, j)`` where both are measured and m(k, i) < m(k, j), +inf elsewhere,
    (T, K, N, N); and the number of measured pairs (as ``Layout._ratios`` in numpy)."""
    cdef Py_ssize_t T = measure.shape[0], K = measure.shape[1], N = measure.shape[2], t, k, i, j, pairs = 0
    out = np.empty((T, K, N, N))
    cdef double[:, :, :, ::1] r = out
    cdef double mi, mj, inf = float("inf")
    cdef Py_ssize_t valid
    for t in range(T):
        for k in range(K):
            valid = 0
            for i in range(N):
                valid += measure[t, k, i] == measure[t, k, i]
            pairs += valid * (valid - 1) // 2
            for i in range(N):
                mi = measure[t, k, i]
                for j in range(N):
                    mj = measure[t, k, j]
                    # NaN compares false: only measured pairs with mi < mj get a ratio
                    r[t, k, i, j] = mi / mj if mi < mj else inf
    return out, pairs


def clip_tags(list start, const double[:, ::1] planes, const long[::1] tag, double min_area):
    """Each part tag's polygon: ``start[k]`` clipped by the rows ``planes`` (nx, ny, h) of that tag
    (``tag``), in their order; None as soon as one has area at most ``min_area`` (as
    :func:`rfcompass.localization.region.tag_polygons`)."""
    cdef Py_ssize_t K = len(start), R = planes.shape[0], k, r, n, i, most = 0
    for k in range(K):
        most = max(most, len(start[k]))
    cdef Py_ssize_t cap = 2 * (most + R) + 8
    cdef double* buf = <double*>malloc(4 * cap * sizeof(double))
    cdef double* px
    cdef double* py
    cdef double mo[6]
    if buf == NULL:
        raise MemoryError()
    px = buf
    py = buf + cap
    out = []
    try:
        for k in range(K):
            n = _load(start[k], px, py)
            for r in range(R):
                if tag[r] != k:
                    continue
                n = _clip_chain(px, py, n, &planes[r, 0], 1, 0.0, 0.0, buf + 2 * cap, buf + 3 * cap, cap)
                if n <= 0:
                    break
            if n == -2:
                raise RuntimeError("clip_tags: a clip outgrew its buffer")
            if n <= 0:
                return None
            _moments(px, py, n, mo)
            if mo[0] <= min_area:
                return None
            out.append([(px[i], py[i]) for i in range(n)])
        return out
    finally:
        free(buf)


def region_summary(const double[:, ::1] mo, const double[:, ::1] bb, const double[::1] w, const double[::1] th,
                   const long[::1] piece, bint single, double min_total):
    """The region's summary from its θ slices (:func:`slice_moments`), as
    :func:`rfcompass.localization.region.solve_region` describes it.

    Slice t has weight ``w[t]`` (its θ step), orientation ``th[t]`` and belongs to the orientation
    range ``piece[t]``; the heaviest range is described. Returns None when the whole volume is at
    most ``min_total``, else (centre (2,), yaw or None, cov (3, 3), extent, volume, total).
    """
    cdef Py_ssize_t T = mo.shape[0], t, n_piece = 0, best = 0
    for t in range(T):
        n_piece = max(n_piece, piece[t] + 1)
    cdef double* buf = <double*>malloc((T + n_piece + 1) * sizeof(double))
    if buf == NULL:
        raise MemoryError()
    cdef double* mass = buf
    cdef double* per = buf + T
    cdef double total = 0, volume = 0, area, cx = 0, cy = 0, sxx = 0, syy = 0, sxy = 0, ss = 0, sc = 0
    cdef double yaw = 0, d, vth = 0, crx = 0, cry = 0, half = 0, dmin = 0, dmax = 0
    cdef double xlo = 0, xhi = 0, ylo = 0, yhi = 0
    cdef bint seen = False
    try:
        for t in range(n_piece):
            per[t] = 0.0
        for t in range(T):
            area = mo[t, 0] if mo[t, 0] > 0.0 else 0.0
            mass[t] = w[t] * area
            total += mass[t]
            per[piece[t]] += mass[t]
        if total <= min_total:
            return None
        for t in range(1, n_piece):
            if per[t] > per[best]:
                best = t
        for t in range(T):
            if piece[t] != best or mo[t, 0] <= 0.0:
                mass[t] = 0.0
                continue
            volume += mass[t]
            cx += w[t] * mo[t, 1]
            cy += w[t] * mo[t, 2]
            sxx += w[t] * mo[t, 3]
            syy += w[t] * mo[t, 4]
            sxy += w[t] * mo[t, 5]
            ss += mass[t] * sin(th[t])
            sc += mass[t] * cos(th[t])
            if not seen:
                xlo, xhi, ylo, yhi = bb[t, 0], bb[t, 1], bb[t, 2], bb[t, 3]
                seen = True
            else:
                xlo = min(xlo, bb[t, 0])
                xhi = max(xhi, bb[t, 1])
                ylo = min(ylo, bb[t, 2])
                yhi = max(yhi, bb[t, 3])
        cx /= volume
        cy /= volume
        cov = np.zeros((3, 3))
        cov[0, 0] = sxx / volume - cx * cx
        cov[1, 1] = syy / volume - cy * cy
        cov[0, 1] = cov[1, 0] = sxy / volume - cx * cy
        extent = [(xlo, xhi), (ylo, yhi), None]
        if single:
            return np.array([cx, cy]), None, cov, tuple(extent), volume, total
        yaw = atan2(ss, sc)
        seen = False
        for t in range(T):
            if piece[t] != best or mo[t, 0] <= 0.0:
                continue
            d = _pymod(th[t] - yaw + PI, TAU) - PI
            vth += mass[t] * d * d
            crx += mass[t] * d * (mo[t, 1] / mo[t, 0] - cx)
            cry += mass[t] * d * (mo[t, 2] / mo[t, 0] - cy)
            if not seen:
                dmin = dmax = d
                half = w[t]
                seen = True
            else:
                dmin = min(dmin, d)
                dmax = max(dmax, d)
                half = max(half, w[t])
        half /= 2.0
        cov[2, 2] = vth / volume
        cov[0, 2] = cov[2, 0] = crx / volume
        cov[1, 2] = cov[2, 1] = cry / volume
        extent[2] = (yaw + dmin - half, yaw + dmax + half)
        return np.array([cx, cy]), yaw, cov, tuple(extent), volume, total
    finally:
        free(buf)
