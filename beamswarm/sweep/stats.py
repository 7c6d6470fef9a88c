"""Kept for old imports: the statistics live in :mod:`beamswarm.stats`."""

from ..stats import PowerLawFit, fit_power_law, z_quantile

__all__ = ["PowerLawFit", "fit_power_law", "z_quantile"]
