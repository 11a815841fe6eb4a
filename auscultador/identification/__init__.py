"""Irregularity identification: alignment, cross level, gauge and vertical profile estimated from the nine
sensor channels of a run, as one estimation problem over the whole record on the model's own graph.

Modules, in the order the data flows: ``measurements`` (the sensor record), ``checks`` (the record's cheap
pre-checks), ``marks`` (known positions), ``sensor_model`` (the sensors as bought: biases, mount, scale
factors, lags, offsets, the encoder's scale and start error), ``drift`` (biases that drift), ``prior``
(track-shaped Gaussian-process priors), ``linearization`` (sensitivities of sensors and slip dynamics by AD),
``problem`` (the banded least-squares problem), ``banded`` (its factorization and selected inversion),
``posterior`` (σ and the amplitudes' EM from it), ``coloured`` (what noise beyond the model adds to σ),
``options`` (the settings), ``estimator`` (Gauss–Newton,
:func:`identify`), ``result`` (the estimate, its files and comparison with a truth), ``record`` (one log
identified to files as the command does it: option ranges, run-length check, provenance).
"""

from .estimator import FIT_CHANNELS, IdentificationOptions, Identifier, identify
from .measurements import Measurements
from .result import OUTPUT_COLUMNS, IdentificationResult, band_pass, compare

__all__ = ["FIT_CHANNELS", "OUTPUT_COLUMNS", "IdentificationOptions", "IdentificationResult", "Identifier",
           "Measurements", "band_pass", "compare", "identify"]
