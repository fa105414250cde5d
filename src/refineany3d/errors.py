"""Project exceptions. Every data error names the file and the record it came from."""

from __future__ import annotations

import re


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


_CREDENTIALS = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*://)(?P<user>[^/@\s:]*)(?::[^/@\s]*)?@")


def redact_url(text: object) -> str:
    """`text` with the password of every URL in it replaced by ***, the user name kept:
    vllm:http://user:pw@host/v1 -> vllm:http://user:***@host/v1 (a bare user@ becomes ***@)."""

    def repl(m: re.Match) -> str:
        has_password = ":" in m.group(0)[len(m.group("scheme")) :]
        return f"{m.group('scheme')}{m.group('user')}:***@" if has_password else f"{m.group('scheme')}***@"

    return _CREDENTIALS.sub(repl, str(text))
