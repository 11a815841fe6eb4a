"""Track builder: a TOML track definition read, validated and built into the thesis's three track files.

- :mod:`.definition`: the definition schema (documented in ``tracks/README.md``) and its validation, every
  refusal an :class:`~auscultador.errors.InputError` naming the file, the entry and the rule
  (:func:`load_definition`);
- :mod:`.elements`, :mod:`.geometry`: the plan, vertical and cant elements and the centre line they build;
- :mod:`.irregularities`, :mod:`.velocity`: the synthesized or measured irregularities, the advance profile;
- :mod:`.build`: :func:`build_arrays` and :func:`build_track` (``geometry`` -> trackInput.txt,
  ``irregularities`` -> trackIrr.txt, ``velocity`` -> velProfile.txt, written by
  :func:`auscultador.io.track_files.write_track`);
- :mod:`.cache`: the shipped tracks, built into the cache on first use rather than committed
  (:func:`shipped_track_dir`, :func:`default_track_dir`);
- :mod:`.plot`: the figures of a built track.

May import :mod:`auscultador.io`, :mod:`auscultador.vehicle` (the speed check) and :mod:`auscultador.errors`;
it writes track files and knows nothing of the CasADi model or the simulation.
"""

from .build import BUILDER_VERSION, build_arrays, build_track
from .cache import default_track_dir, shipped_track_dir
from .definition import BuiltTrack, TrackDefinition, load_definition

__all__ = ["BUILDER_VERSION", "BuiltTrack", "TrackDefinition", "build_arrays", "build_track", "default_track_dir",
           "load_definition", "shipped_track_dir"]
