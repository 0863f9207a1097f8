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


def not_a_file(path) -> str:
    """What is at ``path`` where a regular file was expected, for an InputError's ``found``:
    a directory, a FIFO, a socket, a device, a dangling link, or nothing; for nothing, also
    the names in its folder that are not UTF-8 (a file written under another encoding cannot
    be found by its UTF-8 name). Never opens the path (opening a FIFO would wait forever)."""
    import os
    import stat

    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            return f"a dangling symbolic link (to {os.readlink(path)!r})"
        folder = os.path.dirname(os.path.abspath(path))
        try:
            odd = [n for n in os.listdir(folder) if not _utf8(n)]
        except OSError:
            odd = []
        if odd:
            return (f"no such file (its folder holds {len(odd)} name(s) that are not UTF-8: "
                    f"{', '.join(ascii(n) for n in odd[:3])}; rename them)")
        return "no such file"
    except OSError as e:
        return f"a path that cannot be examined ({e.strerror})"
    m = st.st_mode
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(m):
            return what
    return "a regular file" if stat.S_ISREG(m) else "not a regular file"


def _utf8(name: str) -> bool:
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True
