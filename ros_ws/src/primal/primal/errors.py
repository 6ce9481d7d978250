"""The one error type for bad input: a one-line message naming where."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input (a file, a message, a parameter).

    ``str(err)`` is one line: ``<where>: <what>``, where ``where`` names the
    file and line (``maps/a.map:7``), the field or the robot id.
    """

    def __init__(self, where: str, what: str):
        self.where = where
        self.what = what
        super().__init__(f"{where}: {what}" if where else what)
