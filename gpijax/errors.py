"""The exception types the package raises for bad input.

Every user-facing failure (a bad scenario key, a corrupt policy file, a grid too big for memory,
an output path that cannot be written) is a :class:`GpijaxError` whose message is one line
naming the culprit. The CLI prints it and exits with status 2; library users can catch it.
"""


class GpijaxError(ValueError):
    """Bad input: the message is one line that names the culprit."""


class ScenarioError(GpijaxError):
    """A scenario file, override or reference table is invalid."""


class PolicyFileError(GpijaxError):
    """A policy file is missing data, corrupt, or was solved for another problem."""


class OutputError(GpijaxError):
    """An output path cannot be written (missing or read-only folder, a directory, a bad extension)."""


class LimitError(GpijaxError):
    """A size is beyond what the package will allocate (period, steps, controls, memory)."""
