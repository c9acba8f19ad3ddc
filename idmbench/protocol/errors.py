"""Base error of the project and the protocol's own errors (kept here so the protocol is standalone)."""


class IdmbenchError(Exception):
    """Base of every expected idmbench failure.

    ``retryable``: True when repeating the same call, unchanged, may succeed (a transient link
    problem); False when something must change first (the input, the device, the connection).
    """

    retryable = False


class ProtocolError(IdmbenchError):
    """A protocol rule was broken."""


class LocalProtocolError(ProtocolError):
    """We misused the protocol (bad message to encode, wrong state)."""


class RemoteProtocolError(ProtocolError):
    """The peer sent something that does not decode to a valid message."""
