"""The rail jets: how the model's core sees the track, as one ``(10, 15)`` matrix ``G``.

The SX core of :class:`~auscultador.model.VehicleModel` sees the rails' spline channels only through their local
quadratic Taylor polynomials at the five contacts (see the comment above ``VehicleModel._build_graphs``).
:class:`RailJets` owns that matrix: its layout, its construction from a track's spline jets, the Taylor
polynomial the core evaluates and the chain rule a caller needs to differentiate through it.

Layout: rows are the ten spline channels ``[Rx, Ry, Rz, φt, θt, ψt, alignment, cross_level, gauge, vertical]``
(:data:`RailJets.DESIGN_ROWS`, :data:`RailJets.IRREGULARITY_ROWS`); columns are the contacts
:data:`~auscultador.model.kinematics.CONTACTS` (P, Q, S, T, U) side by side, each ``[g, g', g'']``, so column
``3 k + o`` holds the ``o``-th arc-length derivative at contact ``k``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca

from .kinematics import CONTACTS


class RailJets:
    """The layout of the rail-jet matrix ``G`` and the operations on it (all static: ``G`` is a CasADi or numpy
    matrix, not wrapped)."""

    #: Spline channels (rows): six of the design centre line, four irregularities.
    N_CHANNELS = 10
    DESIGN_ROWS = slice(0, 6)
    IRREGULARITY_ROWS = slice(6, 10)
    #: Derivative orders per contact: g, g', g''.
    N_ORDERS = 3
    CONTACTS = CONTACTS
    N_CONTACTS = len(CONTACTS)
    SHAPE = (N_CHANNELS, N_ORDERS * N_CONTACTS)
    #: Shape of the irregularity rows alone (what an irregularity perturbs).
    IRREGULARITY_SHAPE = (IRREGULARITY_ROWS.stop - IRREGULARITY_ROWS.start, N_ORDERS * N_CONTACTS)

    @staticmethod
    def column(contact: int, order: int) -> int:
        """Column of derivative ``order`` (0, 1, 2) at contact index ``contact`` (0..4, P..U)."""
        return RailJets.N_ORDERS * contact + order

    @staticmethod
    def columns(contact: int) -> slice:
        """The three columns ``[g, g', g'']`` of contact index ``contact``."""
        return slice(RailJets.N_ORDERS * contact, RailJets.N_ORDERS * (contact + 1))

    @staticmethod
    def symbol(name: str = "G", kind=ca.SX):
        """A symbolic ``G`` (SX by default) of the layout's shape."""
        return kind.sym(name, *RailJets.SHAPE)

    @staticmethod
    def assemble(contact_jets: Sequence[Sequence]):
        """``G`` from each contact's ``(g, g', g'')`` column triple, in the order of :data:`CONTACTS`."""
        if len(contact_jets) != RailJets.N_CONTACTS:
            raise ValueError(f"expected the jets of {RailJets.N_CONTACTS} contacts, got {len(contact_jets)}")
        return ca.horzcat(*[ca.horzcat(*jet) for jet in contact_jets])

    @staticmethod
    def from_track(channel_jet: Callable, contact_s: Sequence, p):
        """``G`` from a track's ``channel_jet(s, p) -> (g, g', g'')`` at the contacts' arc lengths."""
        return RailJets.assemble([channel_jet(s, p) for s in contact_s])

    @staticmethod
    def with_irregularities(E, kind=ca.MX):
        """A ``G`` that is ``E`` (shape :data:`IRREGULARITY_SHAPE`) in the irregularity rows and 0 elsewhere."""
        design = RailJets.DESIGN_ROWS.stop - RailJets.DESIGN_ROWS.start
        return ca.vertcat(kind(design, RailJets.SHAPE[1]), E)

    @staticmethod
    def taylor(G, contact: int, d):
        """The channels at distance ``d`` from contact ``contact``'s expansion point: g + g' d + g'' d²/2."""
        c = RailJets.columns(contact)
        return G[:, c.start] + G[:, c.start + 1] * d + G[:, c.start + 2] * d**2 / 2

    @staticmethod
    def derivative_direction(G, G3, contact: int):
        """``(g', g'', g''')`` of contact ``contact``: the s-derivative of its jet ``(g, g', g'')``, for the chain
        rule through the jets (``G3`` holds each contact's g''' as one column, ``(10, 5)``)."""
        c = RailJets.columns(contact)
        return ca.horzcat(G[:, c.start + 1], G[:, c.start + 2], G3[:, contact])

    @staticmethod
    def irregularity_entries(G):
        """The 60 irregularity entries of ``G`` as one column, ordered [contact, order, channel]."""
        rows = range(RailJets.IRREGULARITY_ROWS.start, RailJets.IRREGULARITY_ROWS.stop)
        return ca.vertcat(*[G[r, RailJets.column(k, o)] for k in range(RailJets.N_CONTACTS)
                            for o in range(RailJets.N_ORDERS) for r in rows])
