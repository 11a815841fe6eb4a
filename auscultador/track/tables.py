"""A track as data for compiled code: piecewise-polynomial tables and the C that evaluates them.

The compiled simulator (:mod:`auscultador.simulation.simulator`) is built once per vehicle, so it cannot embed a track.
Instead every spline of a track (design channels, irregularities, advance) is converted here to its local
Taylor coefficients per knot interval (exact: a B-spline is a polynomial on each interval), packed in one
flat float64 array, and evaluated by a small C function that receives the array's address as a number.
On uniform knots the interval is found in O(1), so a track of any length costs the same per evaluation.

Two CasADi ``external`` functions are written in C (:data:`C_SOURCE`) with the CasADi external API:

``au_adv(t, table) -> adv``
    [s_V, v_V, a_V] of the advance at ``t``.
``au_chan(s, table) -> J``
    ``(10, 3)`` [g, g', g''] of the channels [Rx, Ry, Rz, φt, θt, ψt, al, cl, ga, vp] at ``s``, with the
    irregularities already multiplied by the start blend (thesis eq. 5.5), unlike ``Track.channel_jet``.

Each has a hand-written forward derivative (``fwd1_…``: the next derivative of the spline times the seed),
so CasADi's AD and code generation go through them exactly. ``table`` is the address of the array (a user
space address is below 2^53, exact in a double); the array starts with a magic number that the C checks.
:class:`TrackTable` owns the array; whoever passes its :attr:`TrackTable.address` keeps the object alive.
"""

from __future__ import annotations

import numpy as np

from .memo import memo
from .splines import SplineBasis

#: First entry of every table; the C refuses an array that does not start with it.
MAGIC = 7.0210215e6
#: Layout version, part of the C source (so of the compiled library's key).
VERSION = 1
_HEADER = 32          # doubles: magic, version, length, blend flag, blend start, then 3 blocks of 6 at 8, 14, 20
_DEGREE = 5

C_SOURCE = r"""
/* auscultador track tables: piecewise Taylor polynomials on uniform knots (see track/tables.py). */
#include <math.h>
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
#define AU_EXPORT __attribute__ ((visibility ("default")))
#define AU_MAGIC @MAGIC@
#define AU_VERSION @VERSION@

static const double* au_table(const casadi_real* p) {
  const double* T;
  unsigned long long a = (unsigned long long) p[0];
  if (!(p[0] > 0)) return 0;
  T = (const double*) a;
  if (T[0] != AU_MAGIC || T[1] != AU_VERSION) return 0;
  return T;
}

/* derivatives 0..nder (nder <= 3) of the m channels of block b at x into out[r + stride*j] */
static void au_eval(const double* T, int b, double x, int nder, double* out, int row0, int stride) {
  const double* B = T + 8 + 6 * b;
  double a = B[0], h = B[1];
  long n = (long) B[2], m = (long) B[3], off = (long) B[4];
  long i, ch;
  int j, k;
  double d, u;
  if (!(x == x)) {
    for (ch = 0; ch < m; ++ch) for (j = 0; j <= nder; ++j) out[row0 + ch + stride * j] = NAN;
    return;
  }
  u = floor((x - a) / h);
  i = u < 0 ? 0 : (u > n - 1 ? n - 1 : (long) u);
  d = x - (a + i * h);
  for (ch = 0; ch < m; ++ch) {
    const double* c = T + off + (i * m + ch) * 6;
    for (j = 0; j <= nder; ++j) {
      /* j-th derivative of sum_k c_k d^k by Horner: sum_{k>=j} c_k k!/(k-j)! d^(k-j) */
      double acc = 0;
      for (k = 5; k >= j; --k) {
        double f = 1;
        int r;
        for (r = 0; r < j; ++r) f *= (k - r);
        acc = acc * d + f * c[k];
      }
      out[row0 + ch + stride * j] = acc;
    }
  }
}

/* the thesis's start blend (eq. 5.5) and its derivatives 0..3 at s */
static void au_blend(const double* T, double s, double* bl) {
  double x;
  if (T[3] == 0) { bl[0] = 1; bl[1] = bl[2] = bl[3] = 0; return; }
  x = s - T[4];
  if (x <= 0.2) { bl[0] = bl[1] = bl[2] = bl[3] = 0; return; }
  if (x >= 0.5) { bl[0] = 1; bl[1] = bl[2] = bl[3] = 0; return; }
  bl[0] = -(2000.0 / 27) * x * x * x + (700.0 / 9) * x * x - (200.0 / 9) * x + 52.0 / 27;
  bl[1] = -(2000.0 / 9) * x * x + (1400.0 / 9) * x - 200.0 / 9;
  bl[2] = -(4000.0 / 9) * x + 1400.0 / 9;
  bl[3] = -4000.0 / 9;
}

/* channels and derivatives 0..nder at s, irregularities blended (Leibniz), into J[10 x (nder+1)] */
static void au_channels(const double* T, double s, int nder, double* J) {
  double r[4 * 4], bl[4];
  int ch, j, k;
  static const double binom[4][4] = {{1, 0, 0, 0}, {1, 1, 0, 0}, {1, 2, 1, 0}, {1, 3, 3, 1}};
  au_eval(T, 0, s, nder, J, 0, 10);
  au_eval(T, 1, s, nder, r, 0, 4);
  au_blend(T, s, bl);
  for (ch = 0; ch < 4; ++ch)
    for (j = 0; j <= nder; ++j) {
      double acc = 0;
      for (k = 0; k <= j; ++k) acc += binom[j][k] * bl[k] * r[ch + 4 * (j - k)];
      J[6 + ch + 10 * j] = acc;
    }
}

static const casadi_int au_s11[3] = {1, 1, 1};
static const casadi_int au_s31[3] = {3, 1, 1};
static const casadi_int au_s103[3] = {10, 3, 1};

#define AU_BOILERPLATE(NAME, NIN, NOUT) \
  AU_EXPORT casadi_int NAME##_n_in(void) { return NIN; } \
  AU_EXPORT casadi_int NAME##_n_out(void) { return NOUT; } \
  AU_EXPORT int NAME##_work(casadi_int* a, casadi_int* r, casadi_int* iw, casadi_int* w) { \
    if (a) { *a = NIN; } \
    if (r) { *r = NOUT; } \
    if (iw) { *iw = 0; } \
    if (w) { *w = 0; } \
    return 0; } \
  AU_EXPORT int NAME##_checkout(void) { return 0; } \
  AU_EXPORT void NAME##_release(int mem) { (void) mem; } \
  AU_EXPORT void NAME##_incref(void) {} \
  AU_EXPORT void NAME##_decref(void) {}

/* NAME(x, table) -> OUT_NAME, its output of sparsity OUT_SP */
#define AU_PRIMAL(NAME, X_NAME, OUT_NAME, OUT_SP) \
  AU_BOILERPLATE(NAME, 2, 1) \
  AU_EXPORT const casadi_int* NAME##_sparsity_in(casadi_int i) { return i < 2 ? au_s11 : 0; } \
  AU_EXPORT const casadi_int* NAME##_sparsity_out(casadi_int i) { return i == 0 ? OUT_SP : 0; } \
  AU_EXPORT const char* NAME##_name_in(casadi_int i) { return i == 0 ? X_NAME : (i == 1 ? "table" : 0); } \
  AU_EXPORT const char* NAME##_name_out(casadi_int i) { return i == 0 ? OUT_NAME : 0; }

/* fwd1_NAME(x, table, out, fwd_x, fwd_table) -> fwd_out, out and fwd_out of sparsity OUT_SP */
#define AU_FORWARD(NAME, OUT_SP) \
  AU_BOILERPLATE(NAME, 5, 1) \
  AU_EXPORT const casadi_int* NAME##_sparsity_in(casadi_int i) { \
    return i == 2 ? OUT_SP : (i < 5 ? au_s11 : 0); } \
  AU_EXPORT const casadi_int* NAME##_sparsity_out(casadi_int i) { return i == 0 ? OUT_SP : 0; }

/* the start of every function's body: the table checked, nothing to do without an output */
#define AU_TABLE_OR_RETURN \
  const double* T = au_table(arg[1]); \
  (void) iw; (void) w; (void) mem; \
  if (!T) return 1; \
  if (!res[0]) return 0;

/* au_adv(t, table) -> adv (3) */
AU_PRIMAL(au_adv, "t", "adv", au_s31)
AU_EXPORT int au_adv(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  double y[4];
  AU_TABLE_OR_RETURN
  au_eval(T, 2, arg[0][0], 2, y, 0, 1);
  res[0][0] = y[0]; res[0][1] = y[1]; res[0][2] = y[2];
  return 0;
}

/* fwd1_au_adv(t, table, adv, fwd_t, fwd_table) -> fwd_adv (3) */
AU_FORWARD(fwd1_au_adv, au_s31)
AU_EXPORT int fwd1_au_adv(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  double y[4], dt;
  AU_TABLE_OR_RETURN
  dt = arg[3] ? arg[3][0] : 0;
  au_eval(T, 2, arg[0][0], 3, y, 0, 1);
  res[0][0] = y[1] * dt; res[0][1] = y[2] * dt; res[0][2] = y[3] * dt;
  return 0;
}

/* au_chan(s, table) -> J (10 x 3) */
AU_PRIMAL(au_chan, "s", "J", au_s103)
AU_EXPORT int au_chan(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  AU_TABLE_OR_RETURN
  au_channels(T, arg[0][0], 2, res[0]);
  return 0;
}

/* fwd1_au_chan(s, table, J, fwd_s, fwd_table) -> fwd_J (10 x 3) */
AU_FORWARD(fwd1_au_chan, au_s103)
AU_EXPORT int fwd1_au_chan(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  double J[40], ds;
  int k;
  AU_TABLE_OR_RETURN
  ds = arg[3] ? arg[3][0] : 0;
  au_channels(T, arg[0][0], 3, J);
  for (k = 0; k < 30; ++k) res[0][k] = J[k + 10] * ds;
  return 0;
}
""".replace("@MAGIC@", repr(MAGIC)).replace("@VERSION@", str(VERSION))


def taylor_table(basis: SplineBasis, coeffs: np.ndarray) -> np.ndarray:
    """Local Taylor coefficients ``(n_intervals, m, 6)`` of a quintic spline on ``basis``.

    Entry ``[i, c, k]`` is f_c^(k)(x_i)/k! at the left end x_i of interval i (uniform knots of ``basis``),
    so f_c(x) = Σ_k c_k (x − x_i)^k on [x_i, x_{i+1}]: the spline itself, not an approximation.
    """
    if basis.degree != _DEGREE:
        raise ValueError("track tables hold quintic splines")
    n = len(basis.knots) - 2 * basis.degree - 1
    h = (basis.b - basis.a) / n
    left = basis.a + h * np.arange(n)
    from scipy.interpolate import BSpline  # here: a cached track's simulate never needs scipy

    spline = BSpline(basis.knots, np.asarray(coeffs, float).reshape(basis.n_coefficients, -1), basis.degree)
    fact = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])
    cols = [spline(left, nu) / fact[nu] for nu in range(_DEGREE + 1)]     # each (n, m)
    return np.stack(cols, axis=-1)


def _table(basis: SplineBasis, coeffs: np.ndarray, memoized: bool) -> np.ndarray:
    if not memoized:
        return taylor_table(basis, coeffs)
    coeffs = np.asarray(coeffs, float)
    return memo("taylor", (basis, coeffs), lambda: taylor_table(basis, coeffs))


class TrackTable:
    """The flat array the compiled functions read a track from (see the module docstring).

    Parameters
    ----------
    track
        The track (with a profile, or without one: then the advance block is empty and ``au_adv`` must not
        be called).
    p
        Irregularity coefficients (``track.n_p``); the track's own by default. A parametric model's
        simulation passes its ``p`` here.
    """

    def __init__(self, track, p: np.ndarray | None = None):
        # a memoized track's own splines go to the disk memo; a parametric run's many p do not
        own, keep = p is None, track.memoize
        p = track.p0 if p is None else np.asarray(p, float)
        blocks = [(track.design_basis, _table(track.design_basis, track.design_coefficients, keep))]
        blocks.append((track.irregularity_basis, _table(track.irregularity_basis, p.reshape(-1, 4), keep and own)))
        if track.profile is not None:
            blocks.append((track.profile_basis, _table(track.profile_basis, track.profile_coefficients, keep)))
        header = np.zeros(_HEADER)
        header[0], header[1] = MAGIC, VERSION
        if track.blend_start is not None:
            header[3], header[4] = 1.0, float(track.blend_start)
        parts, offset = [header], _HEADER
        for b, (basis, tab) in enumerate(blocks):
            n, m = tab.shape[:2]
            header[8 + 6 * b: 13 + 6 * b] = [basis.a, (basis.b - basis.a) / n, n, m, offset]
            parts.append(tab.reshape(-1))
            offset += tab.size
        header[2] = offset
        self.data = np.ascontiguousarray(np.concatenate(parts))
        self.data.setflags(write=False)

    @property
    def address(self) -> float:
        """The array's address as a float, the ``table`` input of ``au_adv`` / ``au_chan``."""
        addr = self.data.ctypes.data
        if addr >= 2**53:
            raise OverflowError("array address not representable in a double")
        return float(addr)

    @property
    def nbytes(self) -> int:
        return self.data.nbytes
