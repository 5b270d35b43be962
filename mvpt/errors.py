"""User-facing errors.

Everything a user can get wrong (a job key, a scene file, a rig spec) raises
:class:`MvptError` with one line that says what is wrong and what to do.  The
CLI prints that line and exits with status 2; it never shows a traceback for
these.
"""

from __future__ import annotations


class MvptError(Exception):
    """An error caused by the user's input, with a message meant for them.

    ``key`` names the job key or flag at fault (``"rig"``, ``"observers[2].fov"``),
    ``source`` the file (and line, where known) it came from.
    """

    def __init__(self, message: str, *, key: str | None = None, source: str | None = None):
        self.key = key
        self.source = source
        prefix = ""
        if source:
            prefix += f"{source}: "
        if key:
            prefix += f"{key}: "
        super().__init__(prefix + message)
