"""Errors a user can act on. None of them is a traceback from a kernel."""


class TiceboomError(Exception):
    """Base class."""


class SceneError(TiceboomError, ValueError):
    """A scene field is invalid: names the field, the value and what is allowed."""

    def __init__(self, field: str, value, allowed: str, source: str | None = None):
        self.field, self.value, self.allowed, self.source = field, value, allowed, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field} = {value!r}: {allowed}")


class ContactOverflowError(TiceboomError, RuntimeError):
    """A fixed-capacity contact buffer would have dropped a neighbour.
    field: the scene key of that capacity; needed: the count it had to hold."""

    def __init__(self, message: str, field: str = "", needed: int = 0):
        super().__init__(message)
        self.field, self.needed = field, int(needed)


class InstabilityError(TiceboomError, RuntimeError):
    """The run became unphysical (NaN, runaway speed): stopped, state kept."""


class OutputError(TiceboomError, OSError):
    """The outputs cannot be written (folder not writable, disk full) or an
    output folder already holds a run."""


class OutputExistsError(OutputError):
    """The output folder already holds a run: use overwrite or resume."""


class RenderError(TiceboomError, RuntimeError):
    """No offscreen picture can be made on this machine: names what to install."""


class StabilityWarning(UserWarning):
    """numerics.dt is allowed but above what dense packs were measured to stand."""
