"""Sans-I/O connection state of both ends of the link (no sockets, no serial, no clock).

The link is stop-and-wait: the host has at most one request outstanding; every request gets
exactly one reply that echoes its sequence number. Retransmission after a timeout re-sends the
identical frame (same seq, same bytes). The device keeps the last request and its reply; an
identical request (a retransmission because the reply was lost) is not executed again, the cached
reply is queued for re-sending instead. The host drops replies whose seq is not the outstanding
one (late duplicates). Timeouts are the caller's business (this module has no clock).

Host side::

    conn = HostConnection()
    seq, wire = conn.send(GetStatus())          # write wire to the link, remember the time
    conn.receive_data(bytes_from_link)          # whenever bytes arrive
    reply = conn.next_event()                   # Reply(seq, Status(...)) or None = need more
    wire = conn.resend(seq)                     # after a timeout, same bytes again
    conn.abandon(seq)                           # give up (after N retries)

Device side::

    conn = DeviceConnection()
    conn.receive_data(bytes_from_link)
    while (req := conn.next_event()) is not None:
        write(conn.send_reply(req.seq, handle(req.message)))
    write(conn.pending_output())                # cached replies to retransmitted requests
"""

from __future__ import annotations

from dataclasses import dataclass, field

from idmbench.protocol.errors import LocalProtocolError, RemoteProtocolError
from idmbench.protocol.framing import SEQ_MODULUS, Frame, FrameDecoder, encode_frame
from idmbench.protocol.messages import (
    MalformedMessage,
    Message,
    ReplyMessage,
    RequestMessage,
    UnknownMessage,
    decode_message,
    encode_message,
    is_known_type,
    is_request_type,
)

__all__ = ["Request", "Reply", "HostConnection", "DeviceConnection", "HOST_STAT_KEYS", "DEVICE_STAT_KEYS"]


@dataclass(frozen=True)
class Request:
    """Event of :meth:`DeviceConnection.next_event`: a request to execute and answer.

    ``message`` is a :class:`RequestMessage`, or :class:`UnknownMessage` (answer
    ``Nak(ErrorCode.UNKNOWN_MESSAGE)``) or :class:`MalformedMessage` (answer
    ``Nak(ErrorCode.MALFORMED)``)."""

    seq: int
    message: Message


@dataclass(frozen=True)
class Reply:
    """Event of :meth:`HostConnection.next_event`: the answer to the outstanding request.

    ``message`` is a :class:`ReplyMessage`, or :class:`UnknownMessage` / :class:`MalformedMessage`
    if the device sent a reply type this host does not know or a payload that does not decode.
    ``request`` is the request it answers (not part of equality)."""

    seq: int
    message: Message
    request: RequestMessage | None = field(default=None, compare=False)


HOST_STAT_KEYS = ("replies", "dropped_stale", "wrong_direction", "unknown", "malformed", "sent", "retransmissions")
DEVICE_STAT_KEYS = ("requests", "duplicates", "wrong_direction", "unknown", "malformed", "replies")


def _decode_frame(frame: Frame, counters: dict[str, int]) -> Message:
    """Message of an accepted frame; unknown types and bad payloads become stand-in messages."""
    if not is_known_type(frame.msg_type):
        counters["unknown"] += 1
        return UnknownMessage(frame.msg_type, frame.payload)
    try:
        return decode_message(frame.msg_type, frame.payload)
    except RemoteProtocolError as exc:
        counters["malformed"] += 1
        return MalformedMessage(frame.msg_type, frame.payload, str(exc))


class HostConnection:
    """Host end of the link. One request outstanding at a time (stop-and-wait).

    ``first_seq`` is the seq of the first request (0..65535; later ones count up, wrapping at 65536).
    A host session must begin with :class:`Hello`: it is harmless if the device answers it from
    its duplicate cache (left over from a previous session that ended with the same seq).
    """

    def __init__(self, first_seq: int = 0) -> None:
        if isinstance(first_seq, bool) or not isinstance(first_seq, int) or not 0 <= first_seq < SEQ_MODULUS:
            raise LocalProtocolError(f"first_seq must be in 0..{SEQ_MODULUS - 1}, got {first_seq!r}")
        self._decoder = FrameDecoder()
        self._next_seq = first_seq
        self._outstanding: int | None = None
        self._outstanding_request: RequestMessage | None = None
        self._outstanding_wire = b""
        self._counters = dict.fromkeys(HOST_STAT_KEYS, 0)

    # -- state -------------------------------------------------------------------------------

    @property
    def outstanding(self) -> int | None:
        """Seq of the request awaiting its reply, or ``None`` (a new request may be sent)."""
        return self._outstanding

    @property
    def outstanding_request(self) -> RequestMessage | None:
        """The request awaiting its reply, or ``None``."""
        return self._outstanding_request

    @property
    def receiving(self) -> bool:
        """True while bytes of an unterminated frame are buffered (a reply may be arriving)."""
        return self._decoder.buffered > 0

    @property
    def next_seq(self) -> int:
        """Seq the next :meth:`send` will use."""
        return self._next_seq

    @property
    def stats(self) -> dict[str, int]:
        """Framing counters (frames_ok, crc_errors, cobs_errors, oversize, too_short, bad_version,
        bytes_received) plus replies, dropped_stale, wrong_direction, unknown, malformed, sent,
        retransmissions."""
        return {**self._decoder.stats, **self._counters}

    # -- output ------------------------------------------------------------------------------

    def send(self, request: RequestMessage) -> tuple[int, bytes]:
        """Assign the next seq to ``request`` and return ``(seq, wire_bytes)``.

        LocalProtocolError if a request is still outstanding (wait for its reply, or
        :meth:`abandon` it), if ``request`` is not a request message or cannot be encoded.
        """
        if self._outstanding is not None:
            raise LocalProtocolError(
                f"request seq {self._outstanding} is still outstanding: wait for its reply, resend or abandon it"
            )
        if not isinstance(request, RequestMessage):
            raise LocalProtocolError(f"{type(request).__name__} is not a host -> device request")
        msg_type, payload = encode_message(request)
        seq = self._next_seq
        wire = encode_frame(msg_type, seq, payload)
        self._next_seq = (seq + 1) % SEQ_MODULUS
        self._outstanding = seq
        self._outstanding_request = request
        self._outstanding_wire = wire
        self._counters["sent"] += 1
        return seq, wire

    def resend(self, seq: int) -> bytes:
        """The identical wire bytes of the outstanding request ``seq`` (after a reply timeout)."""
        if self._outstanding is None or seq != self._outstanding:
            raise LocalProtocolError(f"seq {seq!r} is not outstanding (outstanding: {self._outstanding})")
        self._counters["retransmissions"] += 1
        return self._outstanding_wire

    def abandon(self, seq: int) -> None:
        """Stop waiting for the reply to ``seq``; a reply arriving later is dropped as stale."""
        if self._outstanding is None or seq != self._outstanding:
            raise LocalProtocolError(f"seq {seq!r} is not outstanding (outstanding: {self._outstanding})")
        self._clear_outstanding()

    def _clear_outstanding(self) -> None:
        self._outstanding = None
        self._outstanding_request = None
        self._outstanding_wire = b""

    # -- input -------------------------------------------------------------------------------

    def receive_data(self, data: bytes) -> None:
        """Bytes received from the link (any amount, any content)."""
        self._decoder.receive_data(data)

    def next_event(self) -> Reply | None:
        """The reply to the outstanding request, or ``None`` if more data is needed.

        Frames that are not replies (bit 7 clear: e.g. our own requests echoed back) and replies
        whose seq is not outstanding are dropped and counted; they never surface here.
        """
        counters = self._counters
        while True:
            frame = self._decoder.next_frame()
            if frame is None:
                return None
            if is_request_type(frame.msg_type):
                counters["wrong_direction"] += 1
                continue
            if frame.seq != self._outstanding:
                counters["dropped_stale"] += 1
                continue
            message = _decode_frame(frame, counters)
            request = self._outstanding_request
            self._clear_outstanding()
            counters["replies"] += 1
            return Reply(frame.seq, message, request)


class DeviceConnection:
    """Device end of the link: yields requests, frames replies, answers retransmissions.

    After :meth:`next_event` has returned a :class:`Request`, the device must answer it with
    :meth:`send_reply` before calling :meth:`next_event` again (every request gets exactly one
    reply). Duplicates found while :meth:`next_event` scans the input are answered from the cache
    into :meth:`pending_output`; write that out after ``next_event()`` returned ``None``.
    """

    def __init__(self) -> None:
        self._decoder = FrameDecoder()
        self._in_progress: int | None = None
        self._last_key: tuple[int, int, bytes] | None = None
        self._last_reply = b""
        self._pending = bytearray()
        self._counters = dict.fromkeys(DEVICE_STAT_KEYS, 0)

    @property
    def in_progress(self) -> int | None:
        """Seq of the request yielded by :meth:`next_event` and not yet answered, or ``None``."""
        return self._in_progress

    @property
    def frames_from_host(self) -> int:
        """Accepted request frames so far, retransmissions included (grows as :meth:`next_event`
        scans the input). Restart the host watchdog whenever it changes."""
        return self._counters["requests"] + self._counters["duplicates"]

    @property
    def stats(self) -> dict[str, int]:
        """Framing counters plus requests, duplicates, wrong_direction, unknown, malformed, replies."""
        return {**self._decoder.stats, **self._counters}

    def receive_data(self, data: bytes) -> None:
        """Bytes received from the link (any amount, any content)."""
        self._decoder.receive_data(data)

    def next_event(self) -> Request | None:
        """The next request to execute, or ``None`` if more data is needed.

        A frame identical (type, seq and payload) to the previous request is a retransmission:
        it is not yielded again; its cached reply is appended to :meth:`pending_output`.
        Frames of reply type (bit 7 set, e.g. our own replies echoed back) are dropped.
        LocalProtocolError if the previous request has not been answered yet.
        """
        if self._in_progress is not None:
            raise LocalProtocolError(f"answer request seq {self._in_progress} with send_reply() first")
        counters = self._counters
        while True:
            frame = self._decoder.next_frame()
            if frame is None:
                return None
            if not is_request_type(frame.msg_type):
                counters["wrong_direction"] += 1
                continue
            key = (frame.msg_type, frame.seq, frame.payload)
            if key == self._last_key:
                counters["duplicates"] += 1
                self._pending += self._last_reply
                continue
            self._last_key = key
            self._last_reply = b""
            self._in_progress = frame.seq
            counters["requests"] += 1
            return Request(frame.seq, _decode_frame(frame, counters))

    def send_reply(self, seq: int, reply: ReplyMessage) -> bytes:
        """Wire bytes of the reply to the request ``seq`` (which must be :attr:`in_progress`).

        The bytes are cached for re-sending if the host retransmits the request. On
        LocalProtocolError (wrong seq, not a reply, unencodable values) nothing changes and the
        request is still in progress: answer it again (e.g. with a Nak).
        """
        if self._in_progress is None or seq != self._in_progress:
            raise LocalProtocolError(f"seq {seq!r} is not the request in progress ({self._in_progress})")
        if not isinstance(reply, ReplyMessage):
            raise LocalProtocolError(f"{type(reply).__name__} is not a device -> host reply")
        msg_type, payload = encode_message(reply)
        wire = encode_frame(msg_type, seq, payload)
        self._last_reply = wire
        self._in_progress = None
        self._counters["replies"] += 1
        return wire

    def pending_output(self) -> bytes:
        """Bytes queued for sending (cached replies to retransmitted requests); clears the queue."""
        out = bytes(self._pending)
        self._pending.clear()
        return out
