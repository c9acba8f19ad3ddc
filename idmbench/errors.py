"""The one exception hierarchy of idmbench (also what the Python API raises: docs/api.md).

::

    IdmbenchError                    every expected failure; the CLI prints it in one line, exit 1
     +-- ConfigError                 bad option, profile or file content, refused before anything moves
     |    +-- UnknownOption          a keyword the API call does not take (also a TypeError)
     +-- RecordingError              a recording that cannot be read or written
     +-- LinkError                   the link to the device failed (port, timeout, peer gone)   retryable
     |    +-- LinkTimeout            no valid answer within the deadline (after retries)        retryable
     |    |    +-- LinkNoisy         the device answers, but too garbled to recover             retryable
     |    +-- DeviceGone             the device process or port vanished (open the bench again)
     +-- DeviceRefused               the device answered NAK (carries the error code)
     +-- BenchFault                  the run stopped on a device fault (laser invalid, ...); data kept
     +-- Interrupted                 Ctrl-C: drive set to 0 V, data kept (exit code 130)
     +-- SessionFailed               a scripted session had a failed or erroring step
     +-- CameraError                 camera frames that cannot be read or written, or disagree (sizes, pixel size)
     +-- TrackingError               frames that cannot be tracked (no target visible; frames that failed)
     +-- ProtocolError               a protocol rule broken (Local...: by us; Remote...: by the peer)
     +-- IdentificationError         (idmbench.ident) recordings that cannot determine the parameters

Every class has a ``retryable`` attribute: True when repeating the same call unchanged may
succeed (a transient link problem: LinkError, LinkTimeout, LinkNoisy); False when the input,
the device or the connection must change first. ``BenchFault`` carries ``tick`` (where the
device stopped) and, from a run, ``result`` (what was kept); ``DeviceRefused`` carries ``code``;
``TrackingError`` carries ``failed_frames``.

Protocol-level errors live in :mod:`idmbench.protocol.errors` and derive from ``IdmbenchError``
too (the protocol package must stay importable on its own, so the base class is defined there
and re-exported here).
"""

from idmbench.protocol.errors import IdmbenchError, ProtocolError, LocalProtocolError, RemoteProtocolError

__all__ = [
    "IdmbenchError",
    "ProtocolError",
    "LocalProtocolError",
    "RemoteProtocolError",
    "ConfigError",
    "UnknownOption",
    "RecordingError",
    "LinkError",
    "LinkTimeout",
    "LinkNoisy",
    "DeviceGone",
    "DeviceRefused",
    "BenchFault",
    "Interrupted",
    "SessionFailed",
    "CameraError",
    "TrackingError",
]


class ConfigError(IdmbenchError):
    """Bad user input (option, profile, session file); refused before the bench moves."""


class UnknownOption(ConfigError, TypeError):
    """A keyword the API call does not take (it is named in the message, with the closest one it does)."""


class RecordingError(IdmbenchError):
    """A recording cannot be read, parsed or written."""


class LinkError(IdmbenchError):
    """The link to the device failed."""

    retryable = True


class LinkTimeout(LinkError):
    """No valid answer from the device within the deadline, retries included."""


class LinkNoisy(LinkTimeout):
    """Replies keep arriving corrupted: retransmission did not get one through."""


class DeviceGone(LinkError):
    """The device process exited or its port closed: open the bench again."""

    retryable = False


class DeviceRefused(IdmbenchError):
    """The device refused a request with a NAK."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.code = code


class BenchFault(IdmbenchError):
    """The run stopped on a device fault; what was recorded before it is kept."""

    def __init__(self, message: str, tick: int | None = None):
        super().__init__(message)
        self.tick = tick


class Interrupted(IdmbenchError):
    """The user interrupted (Ctrl-C); the drive was set to 0 V and the data kept."""

    exit_code = 130


class SessionFailed(IdmbenchError):
    """A scripted session ran, and at least one step failed or errored (details in its report)."""


class CameraError(IdmbenchError):
    """Camera frames that cannot be read or written, or that disagree (mixed sizes, no pixel size)."""


class TrackingError(IdmbenchError):
    """Frames that cannot be tracked: no target visible, or frames whose pose could not be measured."""

    def __init__(self, message: str, failed_frames: tuple[int, ...] = ()):
        super().__init__(message)
        self.failed_frames = failed_frames
