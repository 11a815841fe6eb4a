"""Design geometry of a track: plan, vertical and cant elements integrated into the 11 columns of trackInput.txt.

This module owns the ideal (design) track: the joining rules of the plan elements (straights, clothoids,
circular arcs), vertical elements (grades and circular vertical curves) and cant elements (constant cant and
linear twist ramps) of :mod:`.elements`, and the integration of the centre line.

Conventions (the frame is ``A_t = Rz(psi_t) Ry(theta_t) Rx(phi_t)``, X forward, Y to the left, Z up):

- ``psi_t`` (yaw) grows in a left-hand curve: ``rho_h = dpsi_t/ds > 0`` turns left (counter-clockwise seen
  from +Z). A plan radius is per unit of centre-line arc length: ``|dpsi_t/ds| = 1/R``.
- ``theta_t`` (pitch) is positive when the track goes DOWN (``dRz/ds = -sin(theta_t)``). A grade (rise over
  horizontal run, positive uphill) gives ``theta_t = -atan(grade)``. ``rho_v = dtheta_t/ds`` is positive at a
  crest (going up then down) and negative in a sag.
- ``phi_t`` (roll, cant angle) is positive when the left rail is higher. A left-hand curve (``rho_h > 0``) is
  canted with ``phi_t < 0`` (outer, right rail raised). ``rho_tw = dphi_t/ds``.
- ``dR/ds = A_t [1, 0, 0] = [cos(theta) cos(psi), cos(theta) sin(psi), -sin(theta)]``; the line starts at the
  origin heading along +X.

Every rate (``rho_h``, ``theta_t`` and ``phi_t``) is piecewise linear in s, so the angles are known in closed form
and the positions are integrated with Gauss-Legendre quadrature on every sample interval split at the element
joints (the integrand is analytic between joints), which makes them exact to round-off (~1e-12 m per 100 m).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .elements import CantElement, PiecewiseLinear, PlanElement, VerticalElement

#: Tolerance on curvature continuity at a joint, 1/m.
CURVATURE_TOL = 1e-9
#: Tolerance on angle continuity at a joint, rad.
ANGLE_TOL = 1e-12


def _curv_desc(el: PlanElement, k: float) -> str:
    if el.kind == "straight" or k == 0.0:
        return f"{el.key} ({el.kind}) has curvature 0"
    side = "left" if k > 0 else "right"
    return f"{el.key} ({el.kind}) has curvature {k:.6g} 1/m (radius {1 / abs(k):.6g} m {side})"


def resolve_plan(elements: list[PlanElement], min_radius: float, allow_curvature_jumps: bool = False,
                 path: str | Path | None = None) -> PiecewiseLinear:
    """Join the plan elements into the horizontal curvature ``rho_h(s)``.

    A clothoid takes its start curvature from the element before it (0 at the track start) and its end
    curvature from the element after it (0 at the track end), unless given explicitly, in which case they
    must match the neighbours. Curvature jumps between elements are refused unless allowed.

    Parameters
    ----------
    elements
        The plan elements in order.
    min_radius
        Smallest radius allowed anywhere, m.
    allow_curvature_jumps
        Accept a straight joined directly to an arc (an infinite ``drho_h/ds``).
    path
        The definition file, for messages.

    Returns
    -------
    PiecewiseLinear
        ``rho_h(s)``, 1/m.

    Raises
    ------
    InputError
        If an element is too tight, a clothoid cannot join its neighbours, or the curvature jumps.
    """
    if not elements:
        raise InputError("at least one plan element is required", path, key="plan")
    n = len(elements)
    k0, k1 = _end_curvatures(elements, path)
    _check_radii(elements, k0, k1, min_radius, path)
    if not allow_curvature_jumps:
        for i in range(n - 1):
            if abs(k1[i] - k0[i + 1]) > CURVATURE_TOL:
                raise InputError(
                    f"the horizontal curvature jumps from {k1[i]:.6g} to {k0[i + 1]:.6g} 1/m between "
                    f"{elements[i].key} and {elements[i + 1].key}: put a clothoid between them "
                    "(or set allow_curvature_jumps = true)", path, key=elements[i + 1].key)
    breaks = np.concatenate([[0.0], np.cumsum([e.length for e in elements])])
    return PiecewiseLinear(breaks, k0, k1, [e.key for e in elements])


def _end_curvatures(elements: list[PlanElement], path: str | Path | None) -> tuple[np.ndarray, np.ndarray]:
    """Each element's curvature at its start and its end, a clothoid's free ends taken from its neighbours."""
    n = len(elements)

    def fixed_curv(j: int, at_start: bool) -> float | None:
        """Curvature the element j imposes at its start/end, or None if it is a free clothoid end."""
        if j < 0 or j >= n:
            return 0.0
        e = elements[j]
        if e.kind != "clothoid":
            return e.curvature
        return e.start_curvature if at_start else e.end_curvature

    k0 = np.zeros(n)
    k1 = np.zeros(n)
    for i, e in enumerate(elements):
        if e.kind != "clothoid":
            k0[i] = k1[i] = e.curvature
            continue
        for at_start, given, nb in ((True, e.start_curvature, i - 1), (False, e.end_curvature, i + 1)):
            end_name = "start_curvature" if at_start else "end_curvature"
            neighbour = fixed_curv(nb, at_start=not at_start)
            if neighbour is None:
                raise InputError(
                    f"the clothoid's {'start' if at_start else 'end'} curvature is not defined: its neighbour "
                    f"{elements[nb].key} is a clothoid too; give '{end_name}' explicitly (1/m, + left)",
                    path, key=e.key)
            if given is None:
                value = neighbour
            else:
                value = given
                if 0 <= nb < n and abs(given - neighbour) > CURVATURE_TOL:
                    raise InputError(
                        f"the clothoid {'starts' if at_start else 'ends'} at curvature {given:.6g} 1/m but "
                        f"{_curv_desc(elements[nb], neighbour)}: a clothoid must join its neighbours' curvatures",
                        path, key=f"{e.key}.{end_name}")
            if at_start:
                k0[i] = value
            else:
                k1[i] = value
        if abs(k0[i] - k1[i]) <= CURVATURE_TOL:
            raise InputError(
                f"the clothoid joins equal curvatures ({k0[i]:.6g} 1/m at both ends): it would be a "
                f"{'straight' if k0[i] == 0 else 'circular arc'}; use that element instead", path, key=e.key)
    return k0, k1


def _check_radii(elements: list[PlanElement], k0: np.ndarray, k1: np.ndarray, min_radius: float,
                 path: str | Path | None) -> None:
    """Refuse a radius below ``min_radius`` at any element's end."""
    # Arcs first, so a too-tight arc is reported as such rather than through the clothoid that reaches it.
    order = [i for i, e in enumerate(elements) if e.kind == "arc"] + [
        i for i, e in enumerate(elements) if e.kind == "clothoid"]
    for i in order:
        e = elements[i]
        for k, field in ((k0[i], "start_curvature"), (k1[i], "end_curvature")):
            if k != 0.0 and 1.0 / abs(k) < min_radius * (1 - 1e-12):
                raise InputError(f"radius {1 / abs(k):.6g} m is below the minimum {min_radius:.6g} m "
                                 "(the vehicle's min_curve_radius, or the definition's min_radius)",
                                 path, key=f"{e.key}.{'radius' if e.kind == 'arc' else field}")


def resolve_vertical(elements: list[VerticalElement], total_length: float, min_radius: float,
                     path: str | Path | None = None) -> PiecewiseLinear:
    """Join the vertical elements into the pitch angle ``theta_t(s)``.

    A vertical curve joins the grades before and after it with a constant ``rho_v`` (a circular vertical
    curve, tangent-continuous). The last grade extends to the end of the track.

    Parameters
    ----------
    elements
        Vertical elements; empty for a level track.
    total_length
        Track length (from the plan), m.
    min_radius
        Smallest vertical radius allowed, m.
    path
        The definition file, named in a refusal (a vertical curve too tight or too long for its grades).

    Returns
    -------
    PiecewiseLinear
        ``theta_t(s)``, rad: constant on grades, linear on vertical curves.
    """
    if not elements:
        return PiecewiseLinear([0.0, total_length], [0.0], [0.0], ["vertical"])
    n = len(elements)
    thetas = [None if e.kind == "curve" else -float(np.arctan(e.grade)) for e in elements]
    lengths = []
    t0 = np.zeros(n)
    t1 = np.zeros(n)
    for i, e in enumerate(elements):
        if e.kind == "grade":
            t0[i] = t1[i] = thetas[i]
            lengths.append(e.length)
            continue
        if i == 0 or i == n - 1 or thetas[i - 1] is None or thetas[i + 1] is None:
            raise InputError("a vertical curve must sit between two grades (it joins their slopes)",
                             path, key=e.key)
        t0[i], t1[i] = thetas[i - 1], thetas[i + 1]
        dtheta = abs(t1[i] - t0[i])
        if dtheta <= ANGLE_TOL:
            raise InputError("the vertical curve joins two equal grades: remove it", path, key=e.key)
        length = e.length if e.length is not None else e.radius * dtheta
        radius = length / dtheta
        if radius < min_radius * (1 - 1e-12):
            raise InputError(f"vertical radius {radius:.6g} m is below the minimum {min_radius:.6g} m",
                             path, key=f"{e.key}.{'radius' if e.length is None else 'length'}")
        lengths.append(length)
    return _joined(elements, lengths, t0, t1, total_length, path, "vertical")


def _joined(elements: list, lengths: list[float], v0: np.ndarray, v1: np.ndarray, total_length: float,
            path: str | Path | None, what: str) -> PiecewiseLinear:
    """Elements of the given lengths, values ``v0`` to ``v1`` on each, end to end from s = 0; the last value
    carries on to the end of the track. Refused if they add up to more than the plan's length."""
    breaks = np.concatenate([[0.0], np.cumsum(lengths)])
    keys = [e.key for e in elements]
    if breaks[-1] > total_length * (1 + 1e-12):
        raise InputError(f"the {what} elements add up to {breaks[-1]:.6g} m, longer than the plan's "
                         f"{total_length:.6g} m", path, key=what)
    if breaks[-1] < total_length:
        breaks = np.append(breaks, total_length)
        v0, v1 = np.append(v0, v1[-1]), np.append(v1, v1[-1])
        keys.append(f"{keys[-1]} (continued)")
    return PiecewiseLinear(breaks, v0, v1, keys)


def resolve_cant(elements: list[CantElement], total_length: float,
                 path: str | Path | None = None) -> PiecewiseLinear:
    """Join the cant elements into the roll angle ``phi_t(s)``.

    A ramp changes ``phi_t`` linearly between the constant elements around it (0 at the track start and end
    if it has no neighbour there). The last element's cant extends to the end of the track.

    Parameters
    ----------
    elements
        Cant elements; empty for no cant.
    total_length
        Track length, m.
    path
        The definition file, named in a refusal (two ramps in a row, a cant too large).

    Returns
    -------
    PiecewiseLinear
        ``phi_t(s)``, rad: constant on constant elements, linear on ramps.
    """
    if not elements:
        return PiecewiseLinear([0.0, total_length], [0.0], [0.0], ["cant"])
    n = len(elements)
    p0 = np.zeros(n)
    p1 = np.zeros(n)
    for i, e in enumerate(elements):
        if e.kind == "constant":
            p0[i] = p1[i] = e.phi
            continue
        for j in (i - 1, i + 1):
            if 0 <= j < n and elements[j].kind == "ramp":
                raise InputError(f"a cant ramp must sit between constant-cant elements, not next to "
                                 f"{elements[j].key} (another ramp)", path, key=e.key)
        p0[i] = elements[i - 1].phi if i > 0 else 0.0
        p1[i] = elements[i + 1].phi if i < n - 1 else 0.0
        if abs(p1[i] - p0[i]) <= ANGLE_TOL:
            raise InputError("the cant ramp joins equal cants: remove it", path, key=e.key)
    return _joined(elements, [e.length for e in elements], p0, p1, total_length, path, "cant")


def sample_grid(length: float, ds: float) -> np.ndarray:
    """The arc-length samples: uniform from 0 to ``length`` inclusive with a step ``<= ds``.

    Parameters
    ----------
    length
        Track length, m.
    ds
        Largest step, m.
    """
    n = int(np.ceil(length / ds - 1e-9))
    return np.linspace(0.0, length, n + 1)


# Gauss-Legendre nodes on [-1, 1]: 8 points integrate polynomials of degree 15 exactly; on a 1-cm interval of
# an analytic integrand with curvature <= 0.5 1/m the error is far below round-off.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _tangent(psi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    ct = np.cos(theta)
    return np.stack([ct * np.cos(psi), ct * np.sin(psi), -np.sin(theta)], axis=-1)


def centre_line(rho_h: PiecewiseLinear, theta: PiecewiseLinear, phi: PiecewiseLinear, s: np.ndarray
                ) -> np.ndarray:
    """Integrate the design geometry into the 11 columns of ``trackInput.txt``.

    Parameters
    ----------
    rho_h
        Horizontal curvature ``dpsi_t/ds`` (1/m), piecewise linear.
    theta
        Pitch angle ``theta_t`` (rad), piecewise linear.
    phi
        Cant angle ``phi_t`` (rad), piecewise linear.
    s
        Increasing arc-length samples starting at 0, m.

    Returns
    -------
    numpy.ndarray
        ``(len(s), 11)``: s, phi_t, theta_t, psi_t, rho_h, rho_v, rho_tw, drho_h/ds, Rx, Ry, Rz.
    """
    s = np.asarray(s, dtype=float)
    psi = rho_h.integral(s)
    # Quadrature intervals: the sample intervals split at every joint, so the integrand is smooth on each.
    joints = np.concatenate([rho_h.breaks, theta.breaks])
    joints = joints[(joints > s[0]) & (joints < s[-1])]
    edges = np.union1d(s, joints)
    a, b = edges[:-1], edges[1:]
    half = 0.5 * (b - a)
    x = 0.5 * (a + b)[:, None] + half[:, None] * _GL_X[None, :]
    t = _tangent(rho_h.integral(x), theta(x))
    dr = np.einsum("ijk,j->ik", t, _GL_W) * half[:, None]
    r_edges = np.vstack([np.zeros(3), np.cumsum(dr, axis=0)])
    r = r_edges[np.searchsorted(edges, s)]
    return np.column_stack([
        s, phi(s), theta(s), psi, rho_h(s), theta.derivative(s), phi.derivative(s), rho_h.derivative(s),
        r[:, 0], r[:, 1], r[:, 2]])
