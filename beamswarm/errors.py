"""Exceptions raised by beamswarm.

Every error a user can cause derives from :class:`BeamswarmError`; the CLI turns
each into a one-line message and exit status 2.
"""

from __future__ import annotations


class BeamswarmError(Exception):
    """Base class of all errors beamswarm raises on purpose."""


class ModelError(BeamswarmError, ValueError):
    """A model parameter has the wrong shape, is not finite, or is not (semi)definite."""


class ScenarioError(BeamswarmError, ValueError):
    """A scenario file is missing, unreadable, or has unknown or missing keys."""


class SolverError(BeamswarmError, RuntimeError):
    """A solver did not converge, or an ODE solution blew up."""


class SimulationError(BeamswarmError, RuntimeError):
    """A Monte Carlo run was given bad sizes or overflowed."""
