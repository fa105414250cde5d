"""Project exceptions. Every data error names the file and the record it came from."""

from __future__ import annotations


class RefineAny3DError(Exception):
    """Base class of the project's errors."""


class GeometryError(RefineAny3DError, ValueError):
    """An invalid camera, box or rotation (NaN/inf, non-positive size or focal, not a rotation)."""


class DataError(RefineAny3DError, ValueError):
    """A bad input record. The message names the file and the record (index and id)."""

    def __init__(self, path: object, record: object, reason: str) -> None:
        self.path = str(path)
        self.record = record
        self.reason = reason
        where = f"{self.path}" if record is None else f"{self.path}: {record}"
        super().__init__(f"{where}: {reason}")
