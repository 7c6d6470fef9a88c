"""Reading a small file that a user names (an edge list, a scheduler file): a regular file of at
most a stated size, so that a device such as ``/dev/zero`` or a huge file is refused before it is
read whole. The callers word the error for their own flag or field."""

from __future__ import annotations

import os
import stat

#: What :class:`FileProblem` can say.
MISSING, UNREADABLE, NOT_REGULAR, TOO_LARGE = "missing", "unreadable", "not-regular", "too-large"


class FileProblem(Exception):
    """Why a file was not read: :attr:`kind` (one of the constants above) and :attr:`detail`, the
    system's reason or what the path is instead of a file ("a folder", "a device, pipe or socket")."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind, self.detail = kind, detail


def read_small_file(path, limit: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them (:class:`FileProblem`
    otherwise; at most ``limit + 1`` bytes are read)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise FileProblem(MISSING if isinstance(exc, FileNotFoundError) else UNREADABLE,
                          exc.strerror or str(exc)) from None
    if not stat.S_ISREG(st.st_mode):
        raise FileProblem(NOT_REGULAR, "a folder" if stat.S_ISDIR(st.st_mode) else "a device, pipe or socket")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(limit + 1)
    except OSError as exc:
        raise FileProblem(UNREADABLE, exc.strerror or str(exc)) from None
    if len(raw) > limit:
        raise FileProblem(TOO_LARGE, f"larger than {limit} bytes")
    return raw
