"""The identification's own failure: recordings that cannot determine the parameters."""

from __future__ import annotations

from idmbench.errors import IdmbenchError


class IdentificationError(IdmbenchError):
    """The recordings cannot determine the parameters asked for.

    The message always starts with ``not identifiable:`` and names the recording and the
    reason (too short, no excitation, saturated, inconsistent, ...), so the CLI's one-line
    error is enough for a user to act on.
    """

    def __init__(self, reason: str):
        super().__init__(reason if reason.startswith("not identifiable") else f"not identifiable: {reason}")
