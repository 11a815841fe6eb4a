"""Track geometry: the thesis's files turned into smooth rails r_left(s, p), r_right(s, p) and the advance s_V(t).

The design geometry (centre line R(s) and frame angles φt, θt, ψt) and the four irregularities are fitted by
quintic least-squares B-splines on uniform knots; the rails are then (thesis eq. 3.9)

    r_left(s)  = R(s) + A_t(s) · [0,  L + y_l(s), z_l(s)]
    r_right(s) = R(s) + A_t(s) · [0, −L + y_r(s), z_r(s)]

with y_l = al + ga/2, y_r = al − ga/2, z_l = vp + cl/2, z_r = vp − cl/2 (spec, "Track and rails"). The
irregularity spline coefficients ``p`` are an *input* of every rail graph, so the same graph evaluates a
known track (``p = track.p0``) or estimated irregularities (``p`` as NLP decision variables).

Columns of ``trackInput.txt`` used: s, φt, θt, ψt, Rx, Ry, Rz; the curvature columns are only checked against
the derivatives of the angles (a warning if they disagree), since AD gives the derivatives of the splines.

The prescribed advance: a quintic least-squares spline S(t) fitted to the profile's s column *and* its v
column (weighted by ``profile_time_scale``), so that s_V, v_V = Ṡ and a_V = S̈ are one smooth function and its
derivatives. The file's a column is only compared with S̈ (a warning if they disagree).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..errors import InputError
from ..ramps import smoothstep
from ..rotations import euler_rotation
from .checks import consistency_warnings
from .memo import memo
from .splines import SplineBasis

if TYPE_CHECKING:
    from ..vehicle import VehicleParameters

#: The thesis's start blend (eq. 5.5): the irregularities are zero up to 0.2 m past the blend's start (G2's
#: position at rest), the thesis's cubic up to 0.5 m, then whole. The numpy, CasADi and C (:mod:`.tables`)
#: forms of the cubic are written for these two values.
BLEND_ZERO, BLEND_FULL = 0.2, 0.5
#: Clearance kept between a vehicle's front contacts at rest and the end of the blend's zero stretch; the thesis's
#: vehicle, its front contacts 0.169 m ahead of G2, has 0.031 m.
BLEND_CLEARANCE = 0.03


def blend_shift(vehicle: VehicleParameters | None) -> float:
    """How far ahead of G2's position at rest the start blend begins for ``vehicle``, m.

    0 (the thesis's blend, eq. 5.5) unless the vehicle's front contacts
    (:meth:`~auscultador.VehicleParameters.footprint`) reach within :data:`BLEND_CLEARANCE` of
    :data:`BLEND_ZERO`; then the blend moves ahead so that they stand that far before it, its length unchanged.
    ``None`` (no vehicle known) gives 0.
    """
    if vehicle is None:
        return 0.0
    return max(0.0, vehicle.footprint()[1] + BLEND_CLEARANCE - BLEND_ZERO)


def seed_blend(s: np.ndarray, s_start: float) -> np.ndarray:
    """The thesis's start blend (eq. 5.5) from the blend's start ``s_start`` (:attr:`Track.blend_start`).

    0 up to ``s_start + 0.2``, the thesis's cubic up to ``s_start + 0.5``, then 1.
    """
    x = np.asarray(s, dtype=float) - s_start
    f = -(2000 / 27) * x**3 + (700 / 9) * x**2 - (200 / 9) * x + 52 / 27
    return np.where(x <= BLEND_ZERO, 0.0, np.where(x >= BLEND_FULL, 1.0, f))


@dataclass(frozen=True, eq=False)
class Track:
    """Track data (design, irregularities, advance profile) and its smooth CasADi functions.

    Build with :func:`~auscultador.track.loading.load_track` or :meth:`from_arrays`. The CasADi functions are
    built once, on first use.

    Attributes
    ----------
    design
        ``(n, 11)`` trackInput columns.
    irregularities
        ``(m, 5)`` trackIrr columns as used (after the start blend, if any).
    profile
        ``(k, 4)`` velProfile columns, or ``None`` for a track without a run (identification).
    blend_start
        Where the start blend (eq. 5.5) begins, m: the profile's first s (plus :func:`blend_shift` of the
        vehicle it was built for), or ``None`` for no blend.
    design_spacing, irregularity_spacing
        Knot spacings (m) of the design and irregularity splines.
    memoize
        Keep the spline arrays computed with scipy in the disk memo (:mod:`~auscultador.track.memo`): a track
        read from a folder (:func:`~auscultador.track.loading.load_track`), which later runs read back without
        importing scipy; not the many tracks an identification builds on the way.
    """

    design: np.ndarray
    irregularities: np.ndarray
    profile: np.ndarray | None
    source: Path | None = None
    blend_start: float | None = None
    extension: float = 0.5
    design_spacing: float = 0.05
    irregularity_spacing: float = 0.02
    profile_spacing: float = 0.05
    profile_time_scale: float = 0.05
    warnings_issued: tuple[str, ...] = field(default=(), compare=False)
    memoize: bool = field(default=False, compare=False)

    # ---- construction -------------------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, design: np.ndarray, irregularities: np.ndarray | None = None,
                    profile: np.ndarray | None = None, *, blend: bool = True, source: Path | None = None,
                    vehicle: VehicleParameters | None = None, memoize: bool = False, **spacings: float) -> Track:
        """Build a track from the three tables (same columns as the thesis's files).

        Parameters
        ----------
        design
            trackInput columns ``(n, 11)``.
        irregularities
            trackIrr columns ``(m, 5)``; ``None`` for none.
        profile
            velProfile columns ``(k, 4)``; ``None`` for a track without a run.
        blend
            Apply the thesis's start blend (eq. 5.5) relative to the profile's first s, so that the vehicle
            starts on a track free of irregularities.
        vehicle
            The vehicle to run: a longer one's blend starts further ahead (:func:`blend_shift`); default, and
            for the thesis's vehicle, the thesis's blend.
        memoize
            Keep its spline arrays in the disk memo (:attr:`memoize`).
        spacings
            ``design_spacing``, ``irregularity_spacing``, ``profile_spacing`` overrides (defaults: 0.05 m,
            0.02 m, 0.05 s, or the data's own step where it is coarser), ``extension``.
        """
        design = np.asarray(design, dtype=float)
        if irregularities is None:
            irregularities = np.column_stack([design[:, 0], np.zeros((len(design), 4))])
        irr = np.array(irregularities, dtype=float)
        blend_start = float(profile[0, 0]) + blend_shift(vehicle) if (blend and profile is not None) else None
        # Knots no denser than the data: more coefficients than samples would leave the spline free to
        # wiggle between them.
        spacings.setdefault("design_spacing", max(cls.design_spacing, float(np.median(np.diff(design[:, 0])))))
        spacings.setdefault("irregularity_spacing", max(cls.irregularity_spacing,
                                                        float(np.median(np.diff(irr[:, 0])))))
        if profile is not None:
            spacings.setdefault("profile_spacing", max(cls.profile_spacing,
                                                       float(np.median(np.diff(np.asarray(profile)[:, 3])))))
        track = cls(design=design, irregularities=irr, profile=None if profile is None else np.asarray(profile),
                    source=source, blend_start=blend_start, memoize=memoize, **spacings)
        issued = tuple(consistency_warnings(track))
        # A frozen Track is never mutated: one with warnings is a copy that records them (rare: its splines
        # are fitted again on first use).
        return replace(track, warnings_issued=issued) if issued else track

    def with_profile(self, profile: np.ndarray | None) -> Track:
        """The same track with another advance profile."""
        return replace(self, profile=None if profile is None else np.asarray(profile, float), memoize=False)

    def with_irregularities(self, irregularities: np.ndarray) -> Track:
        """The same design and profile with other irregularities (no blend applied)."""
        return replace(self, irregularities=np.asarray(irregularities, float), memoize=False)

    def _memo(self, kind: str, parts: tuple, compute):
        return memo(kind, parts, compute) if self.memoize else compute()

    # ---- ranges ------------------------------------------------------------------------------------------
    @property
    def data_range(self) -> tuple[float, float]:
        """Arc-length range covered by the data (design ∩ irregularities)."""
        return (max(self.design[0, 0], self.irregularities[0, 0]),
                min(self.design[-1, 0], self.irregularities[-1, 0]))

    @property
    def s_range(self) -> tuple[float, float]:
        """Arc-length domain where the rails are defined: the data continued by :attr:`extension` at both
        ends (straight along the end tangents, irregularities fading to zero), so that a vehicle whose G2
        starts over the first point (the thesis's set-up: its rear wheels 0.1 m before it) stays on rails."""
        a, b = self.data_range
        return a - self.extension, b + self.extension

    def _extension_samples(self, end: str) -> np.ndarray:
        """Arc lengths of the samples added beyond ``end`` ("start" or "end"), at the data's end spacing."""
        d = self.design[:, 0]
        a, b = self.data_range
        if end == "start":
            h = max(d[1] - d[0], 1e-3)
            return a - h * np.arange(int(np.ceil(self.extension / h)), 0, -1)
        h = max(d[-1] - d[-2], 1e-3)
        return b + h * np.arange(1, int(np.ceil(self.extension / h)) + 1)

    @property
    def t_range(self) -> tuple[float, float]:
        """Time span of the advance profile."""
        if self.profile is None:
            raise InputError("this track has no velocity profile", self.source)
        return float(self.profile[0, 3]), float(self.profile[-1, 3])

    # ---- splines ----------------------------------------------------------------------------------------
    @cached_property
    def design_basis(self) -> SplineBasis:
        a, b = self.s_range
        return SplineBasis(a, b, self.design_spacing)

    @cached_property
    def irregularity_basis(self) -> SplineBasis:
        a, b = self.s_range
        return SplineBasis(a, b, self.irregularity_spacing)

    def _inside_data(self, table: np.ndarray) -> np.ndarray:
        """The rows of a table (s in its first column) inside :attr:`data_range`."""
        a, b = self.data_range
        return table[(table[:, 0] >= a - 1e-9) & (table[:, 0] <= b + 1e-9)]

    @cached_property
    def design_coefficients(self) -> np.ndarray:
        """``(n_c, 6)`` coefficients of [Rx, Ry, Rz, φt, θt, ψt](s)."""
        d = self._inside_data(self.design)
        s_in, cols = d[:, 0], d[:, [8, 9, 10, 1, 2, 3]]
        parts_s, parts_c = [s_in], [cols]
        for end, i in (("start", 0), ("end", -1)):
            se = self._extension_samples(end)
            phi, theta, psi = cols[i, 3:]
            tangent = np.array([np.cos(theta) * np.cos(psi), np.cos(theta) * np.sin(psi), -np.sin(theta)])
            ext = np.column_stack([cols[i, :3] + (se - s_in[i])[:, None] * tangent, np.tile(cols[i, 3:], (len(se), 1))])
            parts_s.insert(0 if i == 0 else len(parts_s), se)
            parts_c.insert(0 if i == 0 else len(parts_c), ext)
        x, y, basis = np.concatenate(parts_s), np.vstack(parts_c), self.design_basis
        return self._memo("fit", (basis, x, y), lambda: basis.fit(x, y))

    @cached_property
    def p0(self) -> np.ndarray:
        """The irregularity coefficients of this track, flattened: the rails' parameter ``p``.

        Layout: ``(n_c, 4)`` row-major with columns [alignment, cross_level, gauge, vertical].
        """
        r = self._inside_data(self.irregularities)
        a, b = self.data_range
        s_in, vals = r[:, 0], r[:, 1:]
        lo, hi = self._extension_samples("start"), self._extension_samples("end")
        s_all = np.concatenate([lo, s_in, hi])
        v_all = np.vstack([(1.0 - smoothstep((a - lo) / self.extension))[:, None] * vals[0], vals,
                           (1.0 - smoothstep((hi - b) / self.extension))[:, None] * vals[-1]])
        basis = self.irregularity_basis
        return self._memo("fit", (basis, s_all, v_all), lambda: basis.fit(s_all, v_all)).reshape(-1)

    @property
    def n_p(self) -> int:
        """Length of the irregularity parameter vector."""
        return 4 * self.irregularity_basis.n_coefficients

    @cached_property
    def profile_basis(self) -> SplineBasis:
        t0, t1 = self.t_range
        return SplineBasis(t0, t1, self.profile_spacing)

    @cached_property
    def profile_coefficients(self) -> np.ndarray:
        pr = self.profile
        basis, w = self.profile_basis, self.profile_time_scale
        return self._memo("fit", (basis, pr[:, 3], pr[:, 0], pr[:, 1], w),
                          lambda: basis.fit(pr[:, 3], pr[:, 0], dy=pr[:, 1], derivative_weight=w))

    # ---- CasADi functions (built once per track) ------------------------------------------------------
    @cached_property
    def centre_line(self) -> ca.Function:
        """``centre_line(s) -> (R, angles)``: centre-line position and frame angles [φt, θt, ψt]."""
        s = ca.MX.sym("s")
        y = self.design_basis.casadi(s, self.design_coefficients, 6)
        return ca.Function("centre_line", [s], [y[:3], y[3:]], ["s"], ["R", "angles"])

    def irregularity(self, parametric: bool = False) -> ca.Function:
        """``irregularity(s, p) -> irr``: [alignment, cross_level, gauge, vertical] at arc length ``s``.

        Parameters
        ----------
        parametric
            If true, ``p`` (length :attr:`n_p`) holds the spline coefficients, e.g. NLP decision variables;
            CasADi evaluates such a spline in O(n_p), so keep it for short tracks. If false, the track's own
            coefficients are baked in (O(1) per evaluation) and ``p`` is empty.

        The start blend (seed eq. 5.5) multiplies the spline inside the graph, so the irregularities are
        exactly zero under the vehicle at its start.
        """
        cache = self.__dict__.setdefault("_irr_cache", {})
        if parametric not in cache:
            s = ca.MX.sym("s")
            p = ca.MX.sym("p", self.n_p if parametric else 0)
            irr = self._raw_irregularity(parametric)(s, p) * self.start_blend(s)
            cache[parametric] = ca.Function("irregularity", [s, p], [irr], ["s", "p"], ["irr"])
        return cache[parametric]

    def _raw_irregularity(self, parametric: bool) -> ca.Function:
        cache = self.__dict__.setdefault("_raw_irr_cache", {})
        if parametric not in cache:
            s = ca.MX.sym("s")
            p = ca.MX.sym("p", self.n_p if parametric else 0)
            coeffs = p if parametric else self.p0.reshape(-1, 4)
            cache[parametric] = ca.Function("irregularity_spline", [s, p],
                                            [self.irregularity_basis.casadi(s, coeffs, 4)], ["s", "p"], ["irr"])
        return cache[parametric]

    def channels(self, parametric: bool = False) -> ca.Function:
        """``channels(s, p) -> g``: the spline channels [Rx, Ry, Rz, φt, θt, ψt, al, cl, ga, vp] at ``s``.

        The irregularities are before the start blend; :meth:`rail_geometry` turns ``g`` into rails.
        """
        cache = self.__dict__.setdefault("_channels_cache", {})
        if parametric not in cache:
            s = ca.MX.sym("s")
            p = ca.MX.sym("p", self.n_p if parametric else 0)
            R, ang = self.centre_line(s)
            g = ca.vertcat(R, ang, self._raw_irregularity(parametric)(s, p))
            cache[parametric] = ca.Function("track_channels", [s, p], [g], ["s", "p"], ["g"])
        return cache[parametric]

    def channel_jet(self, parametric: bool = False) -> ca.Function:
        """``channel_jet(s, p) -> (g, dg, ddg)``: the channels and their first two s-derivatives (AD)."""
        cache = self.__dict__.setdefault("_jet_cache", {})
        if parametric not in cache:
            s = ca.MX.sym("s")
            p = ca.MX.sym("p", self.n_p if parametric else 0)
            g = self.channels(parametric)(s, p)
            dg = ca.jacobian(g, s)
            cache[parametric] = ca.Function("track_channel_jet", [s, p], [g, dg, ca.jacobian(dg, s)],
                                            ["s", "p"], ["g", "dg", "ddg"])
        return cache[parametric]

    @cached_property
    def start_blend(self) -> ca.Function:
        """``start_blend(s) -> f``: the thesis's blend (eq. 5.5) from :attr:`blend_start`, or 1 (SX)."""
        s = ca.SX.sym("s")
        if self.blend_start is None:
            f = ca.SX(1)
        else:
            x = s - self.blend_start
            ramp = -(2000 / 27) * x**3 + (700 / 9) * x**2 - (200 / 9) * x + 52 / 27
            f = ca.if_else(x <= BLEND_ZERO, 0, ca.if_else(x >= BLEND_FULL, 1, ramp))
        return ca.Function("start_blend", [s], [f], ["s"], ["f"])

    def rail_geometry(self, half_gauge: float, blend: bool = True) -> ca.Function:
        """``rail_geometry(s, g) -> (r_left, r_right)`` (SX): eq. 3.9 from the spline channels ``g``.

        ``g`` = [Rx, Ry, Rz, φt, θt, ψt, alignment, cross_level, gauge, vertical] at ``s`` (irregularities
        before the start blend, which is applied here; with ``blend=False`` they must include it already,
        and the function depends on no track data).
        """
        s = ca.SX.sym("s")
        g = ca.SX.sym("g", 10)
        R, ang = g[:3], g[3:6]
        irr = g[6:] * self.start_blend(s) if blend else g[6:]
        al, cl, ga, vp = ca.vertsplit(irr)
        At = euler_rotation(ang[0], ang[1], ang[2])
        L = half_gauge
        left = R + At @ ca.vertcat(0, L + al + ga / 2, vp + cl / 2)
        right = R + At @ ca.vertcat(0, -L + al - ga / 2, vp - cl / 2)
        return ca.Function("rail_geometry", [s, g], [left, right], ["s", "g"], ["r_left", "r_right"])

    def rails(self, half_gauge: float, parametric: bool = False) -> ca.Function:
        """``rails(s, p) -> (r_left, r_right)``: the rail centre points at arc length ``s`` (eq. 3.9).

        Parameters
        ----------
        half_gauge
            L, the design distance from the centre line to each rail (a vehicle-file entry in the thesis).
        parametric
            Irregularity coefficients as the input ``p`` (see :meth:`irregularity`) or baked in.
        """
        cache = self.__dict__.setdefault("_rails_cache", {})
        key = (float(half_gauge), bool(parametric))
        if key not in cache:
            cache[key] = self._build_rails(*key)
        return cache[key]

    def _build_rails(self, L: float, parametric: bool) -> ca.Function:
        s = ca.MX.sym("s")
        p = ca.MX.sym("p", self.n_p if parametric else 0)
        # Splines (MX: CasADi's bspline has no SX form) feed one SX function, so the AD graph stays small.
        left, right = self.rail_geometry(L)(s, self.channels(parametric)(s, p))
        return ca.Function("rails", [s, p], [left, right], ["s", "p"], ["r_left", "r_right"])

    @cached_property
    def advance(self) -> ca.Function:
        """``advance(t) -> (s_V, v_V, a_V)``: the prescribed advance and its two derivatives (by AD)."""
        t = ca.MX.sym("t")
        sv = self.profile_basis.casadi(t, self.profile_coefficients, 1)
        v = ca.jacobian(sv, t)
        a = ca.jacobian(v, t)
        return ca.Function("advance", [t], [sv, v, a], ["t"], ["s_V", "v_V", "a_V"])

    # ---- numpy conveniences --------------------------------------------------------------------------
    def design_angles(self, s: np.ndarray) -> np.ndarray:
        """Frame angles [φt, θt, ψt] of the smooth design at ``s`` (``(n, 3)``)."""
        return self.design_basis.evaluate(self.design_coefficients, np.asarray(s))[..., 3:]

    def centre(self, s: np.ndarray) -> np.ndarray:
        """Centre-line position at ``s`` (``(n, 3)``)."""
        return self.design_basis.evaluate(self.design_coefficients, np.asarray(s))[..., :3]

    def irregularities_at(self, s: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """Irregularities [alignment, cross_level, gauge, vertical] at ``s`` (``(n, 4)``), blend included."""
        p = self.p0 if p is None else np.asarray(p)
        s = np.asarray(s, dtype=float)
        out = self.irregularity_basis.evaluate(p.reshape(-1, 4), s)
        if self.blend_start is not None:
            out = out * seed_blend(s, self.blend_start)[..., None]
        return out

    def advance_at(self, t: np.ndarray) -> np.ndarray:
        """``(n, 3)`` [s_V, v_V, a_V] of the smooth advance at times ``t``."""
        c, basis, t = self.profile_coefficients, self.profile_basis, np.asarray(t)
        return self._memo("advance", (basis, c, t),
                          lambda: np.column_stack([basis.evaluate(c, t, nu)[..., 0] for nu in range(3)]))
