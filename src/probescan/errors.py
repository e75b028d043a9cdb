"""The errors probescan raises on purpose, shared by every layer.

This module is a leaf: it imports nothing of ours, so every layer may use it.
The CLI turns any :class:`ProbescanError` into a one-line message and a non-zero
exit status; anything else is a bug.
"""

from __future__ import annotations


class ProbescanError(Exception):
    """Base of every error that is a user's problem rather than a bug."""


class InputError(ProbescanError):
    """Bad input: a file that is missing, unreadable or of the wrong form.

    Parameters
    ----------
    source : str
        The file (or argument) at fault, as the user named it.
    problem : str
        What is wrong with it, in a few words.
    """

    def __init__(self, source: str, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")


class EstimationError(ProbescanError):
    """An estimator could not produce a trustworthy answer (the message says why)."""


class IllConditionedError(EstimationError):
    """The data do not determine the estimate (near-parallel planes, collinear points...)."""


class FrameMismatchError(ProbescanError, ValueError):
    """Transforms or points combined across frames that do not match."""


class HardwareError(ProbescanError):
    """A device failed: a camera timed out, a port vanished, a window could not open,
    or the disk refused a write (the message names the device or file and what to check)."""
