"""The exceptions binpick raises, each with the library's one-line message.

- :class:`Error` is the base of them all.
- :class:`FileError` (also an ``OSError``): a file cannot be opened, read or written.
- :class:`FormatError` (also a ``ValueError``): a file's contents do not follow its format
  (a truncated PCD, a bad header, a corrupt model file, a cell file with a wrong table).
- :class:`InvalidInput` (also a ``ValueError``): anything else the caller can fix: a parameter
  out of range, an empty or non-finite cloud, an array of the wrong shape, degenerate geometry.
"""


class Error(Exception):
    """Base of every binpick error."""


class FileError(Error, OSError):
    """A file cannot be opened, read or written."""


class FormatError(Error, ValueError):
    """A file's contents do not follow its format."""


class InvalidInput(Error, ValueError):
    """A parameter, array or cloud the operation cannot work with."""


__all__ = ["Error", "FileError", "FormatError", "InvalidInput"]
