"""Irregularity identification: the four irregularities estimated from the nine sensor channels."""

from .measurements import Measurements
from .windowed import IdentificationOptions, IdentificationResult, band_pass, compare, identify

__all__ = ["IdentificationOptions", "IdentificationResult", "Measurements", "band_pass", "compare", "identify"]
