"""Exceptions raised by prb_swim.

The library raises; only the CLI maps these to exit codes (2 for bad input).
"""
import math


class PrbSwimError(Exception):
    """Base class of every error prb_swim raises on purpose."""


class SpecError(PrbSwimError, ValueError):
    """A model spec is malformed. The message names the offending key or file."""

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}" if key else message)

    def __reduce__(self):  # picklable across process pools
        return (type(self), (self.key, self.message))


class InputError(PrbSwimError, ValueError):
    """A data file (trace, run, marker file) is missing or malformed."""


class SimulationDiverged(PrbSwimError, RuntimeError):
    """A simulation became numerically unstable.

    Attributes:
        time: simulated time [s] at which the divergence was detected.
        warning: name of the MuJoCo warning or the check that tripped.
    """

    def __init__(self, time: float, warning: str, hint: str = ""):
        self.time = float(time)
        self.warning = warning
        self.hint = hint
        msg = f"simulation diverged at t = {self.time:.6g} s ({warning})"
        if hint:
            msg += f"; {hint}"
        super().__init__(msg)

    def __reduce__(self):  # picklable across process pools
        return (type(self), (self.time, self.warning, self.hint))


def require_positive(name: str, value) -> None:
    """InputError ``--name: must be a positive number`` unless ``value`` is None or finite and > 0."""
    if value is not None and not (value > 0 and math.isfinite(value)):
        raise InputError(f"--{name}: must be a positive number, got {value}")


def one_line(exc: BaseException) -> str:
    """``exc`` as one line: ``TypeName: message`` with its whitespace collapsed."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())
