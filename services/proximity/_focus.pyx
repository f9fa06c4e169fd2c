# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled focusing of :mod:`rfcompass.proximity.methods.multitrack`: the coherence of tag ``r`` at
point ``r`` with the antenna along a pass,

    c_r = |sum_m z[r, m] exp(1j k2 d_rm)| / norm_r,   d_rm = sqrt(|p_r - a_m|² + dz2),

the objective the Nelder–Mead refinements evaluate a few hundred times per pass. numpy built the
(R, M) distance, phase and product arrays on every call; this loops over them once.
"""

from libc.math cimport cos, sin, sqrt


def coherence_at(const double[:, ::1] ant, const double[:, ::1] points, const double complex[:, ::1] z,
                 const double[::1] norm, double k2, double dz2, double[::1] out):
    """Fill ``out[r]`` with the coherence of row ``r`` of ``z`` (R, M) focused at ``points[r]``,
    antenna at ``ant`` (M, 2)."""
    cdef Py_ssize_t r, m, n_m = ant.shape[0]
    cdef double px, py, dx, dy, d, ph, re, im, zr, zi, c, s
    with nogil:
        for r in range(points.shape[0]):
            px = points[r, 0]
            py = points[r, 1]
            re = 0.0
            im = 0.0
            for m in range(n_m):
                dx = px - ant[m, 0]
                dy = py - ant[m, 1]
                d = sqrt(dx * dx + dy * dy + dz2)
                ph = k2 * d
                c = cos(ph)
                s = sin(ph)
                zr = z[r, m].real
                zi = z[r, m].imag
                re = re + (c * zr - s * zi)
                im = im + (c * zi + s * zr)
            out[r] = sqrt(re * re + im * im) / norm[r]
