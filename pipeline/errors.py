"""The project's own exceptions.

Every error about input data names the file, where in it (sample, field, line, channel) and
what was expected, so that a lab can find the fault in its recording.
"""

from __future__ import annotations


class PipelineError(Exception):
    """Base of all errors this package raises on purpose."""


class InputError(PipelineError):
    """A file or value does not have the expected form.

    ``file``: the path; ``where``: sample, field, line or channel; ``expected``: what should be
    there; ``found``: what is there (optional).
    """

    def __init__(self, file, where: str = "", expected: str = "", found: str | None = None):
        self.file = str(file) if file is not None else "<memory>"
        self.where = where
        self.expected = expected
        self.found = found
        parts = [self.file]
        if where:
            parts.append(where)
        msg = ": ".join(parts)
        if expected:
            msg += f": expected {expected}"
        if found is not None:
            msg += f", found {found}"
        super().__init__(msg)


class DataError(PipelineError):
    """The data are readable but unusable for a stage (all-NaN reference, no valid samples...).

    A per-sweep step turns this into a rejection of the sweep with this message as reason.
    """


class ConfigError(PipelineError):
    """Configuration or session file is invalid."""
