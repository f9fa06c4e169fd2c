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
