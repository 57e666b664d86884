"""Exceptions of beam_comfort_ros.

Every error raised on purpose by the package derives from :class:`BeamComfortError`, and from
``ValueError`` (bad values given by the caller) or ``RuntimeError`` (bad data met while running).
"""

from __future__ import annotations


class BeamComfortError(Exception):
    """Root of the package's exceptions."""


class ParameterError(BeamComfortError, ValueError):
    """A parameter has a value that is out of range, of the wrong type, or inconsistent.

    Parameters
    ----------
    name : str
        The parameter's contract name (for example ``"car.mass_kg"``).
    value : object
        The offending value.
    reason : str
        What is wrong with it, in words a user understands.
    """

    def __init__(self, name: str, value: object, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"{name}={value!r}: {reason}")


class DataError(BeamComfortError, ValueError):
    """Input data (samples, stamps, spectra) that cannot be used."""


class BagError(BeamComfortError, RuntimeError):
    """A recording that cannot be read or written."""
