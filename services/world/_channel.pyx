# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled kernel of the one-way channel (:func:`rfcompass.world.channel.one_way`).

The same paths and the same arithmetic as the numpy reference (``channel.one_way_reference``),
operation for operation, one pair (antenna row, tag row) at a time: the images with their wall
reflections and the panels and boxes along their folded paths, the single-bounce scatterers with
the panels and boxes on both legs, the reader's dipole and the tag's pattern on every path. numpy
computes the same as whole arrays, paying a pass over memory and a call per operation per image,
per scatterer leg and per panel; here a pair's paths stay in registers. The loop over rows runs
without the GIL, so :func:`one_way` splits the rows over threads.

Inputs are packed by the Python side (``channel._one_way_compiled``):

- ``walls_eta`` (6, R): each wall's complex permittivity at the row's frequency, in
  ``room.WALL_NAMES`` order; ``walls_thick`` (6,);
- ``panels`` (P, 14): centre, unit normal, width axis, height axis, width, height;
  ``panels_eta`` (P, R), ``panels_thick`` (P,), ``panels_te`` (P,);
- ``boxes`` (B, 9): centre, cos yaw, sin yaw, the three half sizes (shrunk by the margin),
  the field factor of a crossing;
- ``scat`` (S, 5): position, rcs, phase;
- the tag pattern: ``mode`` bit 1 dipole field, bit 2 aspect term; per row the axis' cos / sin,
  ``turn = exp(-1j yaw)``, and the aspect coefficients (R, K, 2).
"""

import numpy as np

from libc.math cimport INFINITY, M_PI, cos, fabs, fmod, sin, sqrt

cdef extern from "complex.h" nogil:
    double complex cexp(double complex)
    double complex csqrt(double complex)
    double creal(double complex)
    double cimag(double complex)
    double cabs(double complex)

cdef double C_LIGHT = 299792458.0


cdef inline double _dipole(double x, double y, double z) noexcept nogil:
    """Vertical half-wave dipole's field pattern for a direction (any length)."""
    cdef double n = sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        n = 1e-12
    cdef double cz = z / n
    if cz < -0.999999:
        cz = -0.999999
    elif cz > 0.999999:
        cz = 0.999999
    return cos(0.5 * M_PI * cz) / sqrt(1.0 - cz * cz)


cdef inline void _slab(double cos_theta, double complex eta, double freq, double thick, bint te,
                       double complex* refl, double complex* trans) noexcept nogil:
    """Reflection and transmission of a slab (materials.Surface.coefficients)."""
    cdef double cos_t = fabs(cos_theta)
    if cos_t < 1e-6:
        cos_t = 1e-6
    elif cos_t > 1.0:
        cos_t = 1.0
    cdef double sin2 = 1.0 - cos_t * cos_t
    cdef double complex root = csqrt(eta - sin2)
    cdef double complex r1
    if te:
        r1 = (cos_t - root) / (cos_t + root)
    else:
        r1 = (eta * cos_t - root) / (eta * cos_t + root)
    cdef double k0 = 2.0 * M_PI * freq / C_LIGHT
    cdef double complex q = k0 * thick * root
    cdef double complex e2 = cexp(-2j * q)
    cdef double complex den = 1.0 - r1 * r1 * e2
    if refl != NULL:
        refl[0] = r1 * (1.0 - e2) / den
    if trans != NULL:
        trans[0] = (1.0 - r1 * r1) * cexp(-1j * q) / den * cexp(1j * (k0 * thick * cos_t))


cdef inline double complex _tag_factor(double dx, double dy, int mode, double ca, double sa, double complex turn,
                                       const double[:, :, ::1] coeffs, Py_ssize_t r, double floor_) noexcept nogil:
    """The tag's one-way factor for a unit direction leaving it (tags.TagRadio pattern)."""
    cdef double out = 1.0
    cdef double c
    if mode & 1:
        c = dx * ca + dy * sa
        if c < -0.999999:
            c = -0.999999
        elif c > 0.999999:
            c = 0.999999
        out = cos(0.5 * M_PI * c) / sqrt(1.0 - c * c)
        if out < floor_:
            out = floor_
    if not (mode & 2):
        return out
    cdef double complex z = (dx + 1j * dy) * turn
    cdef double az = cabs(z)
    if az < 1e-12:
        az = 1e-12
    z = z / az
    cdef double a = 0.0
    cdef double complex zk = 1.0
    cdef Py_ssize_t k
    for k in range(coeffs.shape[1]):
        zk = zk * z
        a = a + (coeffs[r, k, 0] * creal(zk) + coeffs[r, k, 1] * cimag(zk))
    return out * cexp(-0.5j * a)


cdef inline bint _crossed(const double* p0, const double* p1, const double[:, ::1] boxes, Py_ssize_t b) noexcept nogil:
    """Whether segment p0 → p1 passes through box ``b`` (room.Box.crossed)."""
    cdef double cx = boxes[b, 0], cy = boxes[b, 1], cz = boxes[b, 2]
    cdef double c = boxes[b, 3], s = boxes[b, 4]
    cdef double hz = boxes[b, 7]
    cdef double z0 = p0[2] - cz, z1 = p1[2] - cz
    cdef double zmin = z0 if z0 < z1 else z1
    cdef double zmax = z0 if z0 > z1 else z1
    if not (zmin < hz and zmax > -hz):
        return False
    cdef double ex = p0[0] - cx, ey = p0[1] - cy
    cdef double fx = p1[0] - p0[0], fy = p1[1] - p0[1]
    cdef double q[3]
    cdef double d[3]
    q[0] = ex * c + ey * s
    q[1] = ex * (-s) + ey * c
    q[2] = z0
    d[0] = fx * c + fy * s
    d[1] = fx * (-s) + fy * c
    d[2] = p1[2] - p0[2]
    cdef double lo = -INFINITY, hi = INFINITY, ta, tb, h, l, u
    cdef int a
    for a in range(3):
        h = boxes[b, 5 + a]
        if d[a] == 0.0:
            if fabs(q[a]) <= h:
                l, u = -INFINITY, INFINITY
            else:
                l, u = INFINITY, -INFINITY
        else:
            ta = (-h - q[a]) / d[a]
            tb = (h - q[a]) / d[a]
            l = ta if ta < tb else tb
            u = ta if ta > tb else tb
        if l > lo:
            lo = l
        if u < hi:
            hi = u
    if lo < 0.0:
        lo = 0.0
    if hi > 1.0:
        hi = 1.0
    return lo < hi


cdef inline double complex _leg(const double* p0, const double* p1, Py_ssize_t r, double freq,
                                const double[:, ::1] panels, const double complex[:, ::1] panels_eta,
                                const double[::1] panels_thick, const int[::1] panels_te,
                                const double[:, ::1] boxes, double t_eps) noexcept nogil:
    """Panels' transmission times boxes' diffraction loss along p0 → p1 (channel._leg_factor)."""
    cdef double complex out = 1.0
    cdef double complex trans
    cdef double bf = 1.0
    cdef double dx = p1[0] - p0[0], dy = p1[1] - p0[1], dz = p1[2] - p0[2]
    cdef double seg, den, t, qx, qy, qz
    cdef Py_ssize_t i
    if panels.shape[0]:
        seg = sqrt(dx * dx + dy * dy + dz * dz)
        for i in range(panels.shape[0]):
            den = dx * panels[i, 3] + dy * panels[i, 4] + dz * panels[i, 5]
            if not fabs(den) > 1e-12:
                continue
            t = ((panels[i, 0] - p0[0]) * panels[i, 3] + (panels[i, 1] - p0[1]) * panels[i, 4]
                 + (panels[i, 2] - p0[2]) * panels[i, 5]) / den
            if not (t > t_eps and t < 1.0 - t_eps):
                continue
            qx = p0[0] + t * dx - panels[i, 0]
            qy = p0[1] + t * dy - panels[i, 1]
            qz = p0[2] + t * dz - panels[i, 2]
            if not (fabs(qx * panels[i, 6] + qy * panels[i, 7] + qz * panels[i, 8]) <= 0.5 * panels[i, 12]
                    and fabs(qx * panels[i, 9] + qy * panels[i, 10] + qz * panels[i, 11]) <= 0.5 * panels[i, 13]):
                continue
            _slab(fabs(den) / seg, panels_eta[i, r], freq, panels_thick[i], panels_te[i], NULL, &trans)
            out = out * trans
    for i in range(boxes.shape[0]):
        if _crossed(p0, p1, boxes, i):
            bf = bf * boxes[i, 8]
    return out * bf


cdef inline double _fold(double x, double length) noexcept nogil:
    """``length - |mod(x, 2 length) - length|`` with numpy's mod (the sign of the divisor)."""
    cdef double m = 2.0 * length
    cdef double r = fmod(x, m)
    if r != 0.0:
        if (r < 0.0) != (m < 0.0):
            r = r + m
    else:
        r = 0.0
    return length - fabs(r - length)


def one_way_rows(Py_ssize_t start, Py_ssize_t stop,
                 const double[:, ::1] antenna, const double[:, ::1] tag, const double[::1] freq,
                 const double[::1] size, const int[:, ::1] images,
                 const double complex[:, ::1] walls_eta, const double[::1] walls_thick,
                 const double[:, ::1] panels, const double complex[:, ::1] panels_eta,
                 const double[::1] panels_thick, const int[::1] panels_te,
                 const double[:, ::1] boxes, const double[:, ::1] scat,
                 int mode, const double[::1] yaw_c, const double[::1] yaw_s, const double complex[::1] turn,
                 const double[:, :, ::1] coeffs, double floor_, double t_eps,
                 double complex[::1] out):
    """Fill ``out[start:stop]`` with the one-way channel of rows ``start..stop-1``."""
    cdef Py_ssize_t r, m, a, s, j, jj, n_t
    cdef int u, lo, hi, ua, cnt, w
    cdef double f, k, lam, length, cos_i, x, tt, d1, d2, sz, m1, m2, pre
    cdef double ant[3]
    cdef double tg[3]
    cdef double img[3]
    cdef double v[3]
    cdef double dd[3]
    cdef double pts[8][3]
    cdef double ts[8]
    cdef double pos[3]
    cdef double complex amp, h, hs, refl, pw, fold
    cdef bint legs = panels.shape[0] > 0 or boxes.shape[0] > 0
    with nogil:
        for r in range(start, stop):
            f = freq[r]
            k = 2.0 * M_PI * f / C_LIGHT
            lam = C_LIGHT / f
            for a in range(3):
                ant[a] = antenna[r, a]
                tg[a] = tag[r, a]
            h = 0.0
            for m in range(images.shape[0]):
                for a in range(3):
                    u = images[m, a]
                    if u % 2 == 0:
                        img[a] = tg[a] + u * size[a]
                    else:
                        img[a] = -tg[a] + (u + 1) * size[a]
                    v[a] = ant[a] - img[a]
                length = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                amp = lam / (4.0 * M_PI * length) * cexp(-1j * (k * length)) * _dipole(-v[0], -v[1], -v[2])
                if mode:
                    amp = amp * _tag_factor((-v[0] if images[m, 0] % 2 else v[0]) / length,
                                            (-v[1] if images[m, 1] % 2 else v[1]) / length,
                                            mode, yaw_c[r], yaw_s[r], turn[r], coeffs, r, floor_)
                for a in range(3):
                    u = images[m, a]
                    if u == 0:
                        continue
                    cos_i = fabs(v[a]) / length
                    ua = u if u > 0 else -u
                    if u > 0:
                        lo, hi = ua // 2, (ua + 1) // 2
                    else:
                        lo, hi = (ua + 1) // 2, ua // 2
                    for w in range(2):
                        cnt = lo if w == 0 else hi
                        if cnt:
                            _slab(cos_i, walls_eta[2 * a + w, r], f, walls_thick[2 * a + w], a < 2, &refl, NULL)
                            pw = refl
                            for j in range(1, cnt):
                                pw = pw * refl
                            amp = amp * pw
                if legs:
                    # the real path: the unfolded line cut where it meets a wall plane, folded back
                    for a in range(3):
                        dd[a] = ant[a] - img[a]
                    ts[0] = 0.0
                    ts[1] = 1.0
                    n_t = 2
                    for a in range(3):
                        u = images[m, a]
                        if u == 0 or dd[a] == 0.0:
                            continue
                        if u > 0:
                            lo, hi = 1, u
                        else:
                            lo, hi = u + 1, 0
                        for j in range(lo, hi + 1):
                            tt = (j * size[a] - img[a]) / dd[a]
                            if tt < 0.0:
                                tt = 0.0
                            elif tt > 1.0:
                                tt = 1.0
                            # insertion into the sorted cut parameters
                            jj = n_t
                            while jj > 0 and ts[jj - 1] > tt:
                                ts[jj] = ts[jj - 1]
                                jj -= 1
                            ts[jj] = tt
                            n_t += 1
                    for j in range(n_t):
                        for a in range(3):
                            pts[j][a] = _fold(img[a] + ts[j] * dd[a], size[a])
                    fold = 1.0
                    for j in range(n_t - 1):
                        fold = fold * _leg(pts[j], pts[j + 1], r, f, panels, panels_eta, panels_thick, panels_te,
                                           boxes, t_eps)
                    amp = amp * fold
                h = h + amp
            if scat.shape[0]:
                hs = 0.0
                pre = lam / (4.0 * M_PI)
                for s in range(scat.shape[0]):
                    for a in range(3):
                        pos[a] = scat[s, a]
                        v[a] = pos[a] - ant[a]
                        dd[a] = pos[a] - tg[a]
                    d1 = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                    d2 = sqrt(dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2])
                    sz = sqrt(scat[s, 3])
                    m1 = d1 if d1 > sz else sz
                    m2 = d2 if d2 > sz else sz
                    amp = (pre * sqrt(scat[s, 3] / (4.0 * M_PI)) / (m1 * m2)
                           * cexp(-1j * (k * (d1 + d2) - scat[s, 4])) * _dipole(v[0], v[1], v[2]))
                    if mode:
                        x = d2 if d2 > 1e-12 else 1e-12
                        amp = amp * _tag_factor(dd[0] / x, dd[1] / x, mode, yaw_c[r], yaw_s[r], turn[r], coeffs, r,
                                                floor_)
                    if legs:
                        amp = amp * _leg(ant, pos, r, f, panels, panels_eta, panels_thick, panels_te, boxes, t_eps)
                        amp = amp * _leg(pos, tg, r, f, panels, panels_eta, panels_thick, panels_te, boxes, t_eps)
                    hs = hs + amp
                h = h + hs
            out[r] = h
