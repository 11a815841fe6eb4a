"""A dict of CasADi Functions whose costly entries are built on first use (``VehicleModel.functions``).

Imports nothing of the package: the vehicle model gives it the entries it has and a callable for the rest.
"""

from __future__ import annotations


class LazyFunctions(dict):
    """``VehicleModel.functions``: a dict whose track-dependent entries are built on first access.

    Any read that needs them (a missing key, iteration, ``len``, ``in``) builds them once and adds them.
    """

    def __init__(self, eager: dict, build):
        super().__init__(eager)
        self._build = build

    def _fill(self) -> None:
        if self._build is not None:
            build, self._build = self._build, None
            super().update(build())

    def __missing__(self, key):
        self._fill()
        if dict.__contains__(self, key):
            return dict.__getitem__(self, key)
        raise KeyError(key)

    def __contains__(self, key) -> bool:
        if not dict.__contains__(self, key):
            self._fill()
        return dict.__contains__(self, key)

    def get(self, key, default=None):
        return self[key] if key in self else default

    def __iter__(self):
        self._fill()
        return super().__iter__()

    def __len__(self) -> int:
        self._fill()
        return super().__len__()

    def keys(self):
        self._fill()
        return super().keys()

    def values(self):
        self._fill()
        return super().values()

    def items(self):
        self._fill()
        return super().items()

    def copy(self) -> dict:
        self._fill()
        return dict(super().items())
