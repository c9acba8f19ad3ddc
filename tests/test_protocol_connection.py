"""Connections: host <-> device conversations in memory, retransmission, duplicate detection."""

from __future__ import annotations

import random
from collections import deque

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idmbench.protocol import (
    DEVICE_STAT_KEYS,
    FRAME_STAT_KEYS,
    HOST_STAT_KEYS,
    MAX_DATA_SAMPLES,
    Ack,
    Configure,
    Data,
    DeviceConnection,
    DeviceState,
    ErrorCode,
    FaultCode,
    GetStatus,
    Hello,
    HelloReply,
    HostConnection,
    LocalProtocolError,
    MalformedMessage,
    Nak,
    Read,
    Reply,
    Request,
    Reset,
    Setup,
    Start,
    Status,
    Stop,
    UnknownMessage,
    Wave,
    encode_frame,
    encode_message,
)


class MiniDevice:
    """Just enough device behaviour to hold a conversation (the real one is firmware_sim)."""

    def __init__(self, n_samples: int = 3500) -> None:
        self.conn = DeviceConnection()
        self.executed: list[tuple[int, object]] = []
        self.state = DeviceState.IDLE
        self.n_samples = n_samples
        self.stored = 0
        self.oldest = 0

    def handle(self, seq: int, msg) -> object:
        self.executed.append((seq, msg))
        if isinstance(msg, UnknownMessage):
            return Nak(ErrorCode.UNKNOWN_MESSAGE, f"type 0x{msg.type_byte:02X}")
        if isinstance(msg, MalformedMessage):
            return Nak(ErrorCode.MALFORMED, msg.reason[:200])
        if isinstance(msg, Hello):
            return HelloReply(1, "minidev", "0.0", 20000, 128, 100000, 100.0, 2000.0, 4096)
        if isinstance(msg, Configure):
            if not 0 < msg.duty < 1:
                return Nak(ErrorCode.BAD_PARAMETER, f"duty {msg.duty} outside (0, 1)")
            self.state = DeviceState.CONFIGURED
            return Ack()
        if isinstance(msg, Start):
            if self.state != DeviceState.CONFIGURED:
                return Nak(ErrorCode.NOT_CONFIGURED, "configure first")
            self.state = DeviceState.DONE  # the whole run happens at once here
            self.stored = self.n_samples
            self.oldest = 0
            return Ack()
        if isinstance(msg, GetStatus):
            return Status(self.state, self.stored, self.n_samples, self.stored, self.oldest, FaultCode.NONE, 0)
        if isinstance(msg, Read):
            if not self.oldest <= msg.start <= self.stored:
                return Nak(ErrorCode.OUT_OF_RANGE, f"start {msg.start} outside [{self.oldest}, {self.stored}]")
            self.oldest = msg.start
            n = min(msg.max_count, MAX_DATA_SAMPLES, self.stored - msg.start)
            idx = range(msg.start, msg.start + n)
            return Data(msg.start, tuple(i * 7 + 0x1000_0000 for i in idx), bytes(i & 0xFF for i in idx))
        return Ack()

    def receive(self, data: bytes) -> bytes:
        """Feed bytes, execute the requests, return every byte the device writes back."""
        self.conn.receive_data(data)
        out = bytearray()
        while (req := self.conn.next_event()) is not None:
            assert isinstance(req, Request)
            out += self.conn.send_reply(req.seq, self.handle(req.seq, req.message))
        out += self.conn.pending_output()
        return bytes(out)


def deliver(data: bytes, receiver, bytewise: bool) -> list:
    """Give data to a connection (whole or one byte per call) and collect its events/output."""
    chunks = [data[i : i + 1] for i in range(len(data))] if bytewise else [data]
    results = []
    for chunk in chunks:
        if isinstance(receiver, MiniDevice):
            results.append(receiver.receive(chunk))
        else:
            receiver.receive_data(chunk)
            while (ev := receiver.next_event()) is not None:
                results.append(ev)
    return results


def transact(host: HostConnection, dev: MiniDevice, request, bytewise: bool = False) -> Reply:
    seq, wire = host.send(request)
    back = b"".join(deliver(wire, dev, bytewise))
    events = deliver(back, host, bytewise)
    assert len(events) == 1, events
    assert events[0].seq == seq and host.outstanding is None
    return events[0]


# ---------------------------------------------------------------------------------------------
# conversation


@pytest.mark.parametrize("bytewise", [False, True], ids=["whole", "bytewise"])
def test_conversation(bytewise: bool) -> None:
    host, dev = HostConnection(), MiniDevice(n_samples=3500)

    hello = transact(host, dev, Hello(), bytewise)
    assert hello.seq == 0
    assert hello.message == HelloReply(1, "minidev", "0.0", 20000, 128, 100000, 100.0, 2000.0, 4096)

    bad = transact(host, dev, Configure(Wave.SAWTOOTH, 80.0, 500.0, 1.2, 10, 0, Setup.IDM), bytewise)
    assert bad.message == Nak(ErrorCode.BAD_PARAMETER, "duty 1.2 outside (0, 1)")

    assert transact(host, dev, Configure(Wave.SAWTOOTH, 80.0, 500.0, 0.9, 10, 0, Setup.IDM), bytewise).message == Ack()
    assert transact(host, dev, Start(), bytewise).message == Ack()

    status = transact(host, dev, GetStatus(), bytewise).message
    assert isinstance(status, Status) and status.state is DeviceState.DONE and status.samples_stored == 3500

    words: list[int] = []
    codes = bytearray()
    start = 0
    sizes = []
    while True:
        data = transact(host, dev, Read(start, 100_000), bytewise).message
        assert isinstance(data, Data) and data.start == start
        if not data.words:
            break
        sizes.append(len(data.words))
        words += data.words
        codes += data.codes
        start += len(data.words)
    assert sizes == [1600, 1600, 300]
    assert words == [i * 7 + 0x1000_0000 for i in range(3500)]
    assert bytes(codes) == bytes(i & 0xFF for i in range(3500))

    final = transact(host, dev, GetStatus(), bytewise).message
    assert final.oldest_sample == 3500  # every sample acknowledged by the last Read
    assert transact(host, dev, Read(0, 10), bytewise).message.error is ErrorCode.OUT_OF_RANGE

    hs, ds = host.stats, dev.conn.stats
    assert set(hs) == set(FRAME_STAT_KEYS) | set(HOST_STAT_KEYS)
    assert set(ds) == set(FRAME_STAT_KEYS) | set(DEVICE_STAT_KEYS)
    n = len(dev.executed)
    assert hs["frames_ok"] == hs["replies"] == hs["sent"] == n == ds["requests"] == ds["replies"] == ds["frames_ok"]
    for counters in (hs, ds):
        assert all(counters[k] == 0 for k in ("crc_errors", "cobs_errors", "oversize", "too_short", "bad_version"))
    assert hs["dropped_stale"] == ds["duplicates"] == 0


def test_conversation_through_line_noise() -> None:
    host, dev = HostConnection(), MiniDevice(n_samples=100)
    rng = random.Random(3)
    for req in [Hello(), Configure(Wave.SINE, 1.0, 1.0, 0.5, 1, 0, Setup.PIEZO), Start(), Read(0, 50), GetStatus()]:
        seq, wire = host.send(req)
        noise = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        back = dev.receive(noise + wire)
        host.receive_data(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))) + back)
        ev = host.next_event()
        assert ev is not None and ev.seq == seq
    assert len(dev.executed) == 5
    assert host.stats["frames_ok"] == 5


def test_seq_wraps_after_65535() -> None:
    host, dev = HostConnection(first_seq=65530), MiniDevice()
    seqs = [transact(host, dev, GetStatus()).seq for _ in range(10)]
    assert seqs == [65530, 65531, 65532, 65533, 65534, 65535, 0, 1, 2, 3]
    assert len(dev.executed) == 10  # same bytes, different seq: executed every time
    assert host.next_seq == 4


def test_identical_request_with_new_seq_is_executed_again() -> None:
    host, dev = HostConnection(), MiniDevice()
    transact(host, dev, Stop())
    transact(host, dev, Stop())
    assert [s for s, _ in dev.executed] == [0, 1]


# ---------------------------------------------------------------------------------------------
# retransmission and duplicate detection


def test_lost_reply_is_resent_from_cache_not_re_executed() -> None:
    host, dev = HostConnection(), MiniDevice()
    transact(host, dev, Configure(Wave.SINE, 1.0, 10.0, 0.5, 1, 0, Setup.IDM))
    seq, wire = host.send(Start())
    lost = dev.receive(wire)  # executed; the reply is lost on the way
    assert lost and len(dev.executed) == 2
    assert host.next_event() is None
    again = host.resend(seq)  # the host's timeout
    assert again == wire
    back = dev.receive(again)
    assert back == lost  # byte-identical cached reply
    assert len(dev.executed) == 2  # Start not executed twice
    assert dev.conn.stats["duplicates"] == 1
    host.receive_data(back)
    assert host.next_event() == Reply(seq, Ack())
    assert host.stats["retransmissions"] == 1


@pytest.mark.parametrize("bytewise", [False, True], ids=["whole", "bytewise"])
def test_late_reply_and_cached_duplicate(bytewise: bool) -> None:
    """The device was slow: the host retransmitted, then both the reply and its copy arrive."""
    host, dev = HostConnection(), MiniDevice()
    seq, wire = host.send(Hello())
    first = dev.receive(wire)
    second = dev.receive(host.resend(seq))
    assert first == second and len(dev.executed) == 1
    events = deliver(first + second, host, bytewise)
    assert [type(e.message) for e in events] == [HelloReply]
    assert host.stats["dropped_stale"] == 1
    assert host.outstanding is None


def test_lost_request_is_executed_once_on_retransmission() -> None:
    host, dev = HostConnection(), MiniDevice()
    seq, wire = host.send(Reset())
    # the first copy is lost; the device never saw it
    back = dev.receive(host.resend(seq))
    assert len(dev.executed) == 1 and dev.conn.stats["duplicates"] == 0
    host.receive_data(back)
    assert host.next_event() == Reply(seq, Ack())


def test_corrupted_request_then_retransmission() -> None:
    host, dev = HostConnection(), MiniDevice()
    seq, wire = host.send(Configure(Wave.SINE, 1.0, 10.0, 0.5, 1, 0, Setup.IDM))
    bad = bytearray(wire)
    bad[10] ^= 0x04
    assert dev.receive(bytes(bad)) == b""
    assert dev.conn.stats["crc_errors"] + dev.conn.stats["cobs_errors"] == 1
    host.receive_data(dev.receive(host.resend(seq)))
    assert host.next_event() == Reply(seq, Ack())
    assert len(dev.executed) == 1


def test_many_retransmissions_of_one_request() -> None:
    host, dev = HostConnection(), MiniDevice()
    seq, wire = host.send(Start())
    outputs = [dev.receive(wire)] + [dev.receive(host.resend(seq)) for _ in range(5)]
    assert len(set(outputs)) == 1 and len(dev.executed) == 1
    assert dev.conn.stats["duplicates"] == 5
    host.receive_data(b"".join(outputs))
    assert host.next_event() == Reply(seq, Nak(ErrorCode.NOT_CONFIGURED, "configure first"))
    assert host.next_event() is None
    assert host.stats["dropped_stale"] == 5


def test_abandoned_request_reply_is_dropped_as_stale() -> None:
    host, dev = HostConnection(), MiniDevice()
    seq, wire = host.send(GetStatus())
    late = dev.receive(wire)
    host.abandon(seq)
    assert host.outstanding is None
    with pytest.raises(LocalProtocolError):
        host.resend(seq)
    seq2, wire2 = host.send(Hello())
    assert seq2 == seq + 1
    host.receive_data(late + dev.receive(wire2))
    ev = host.next_event()
    assert ev is not None and ev.seq == seq2 and isinstance(ev.message, HelloReply)
    assert host.stats["dropped_stale"] == 1


def test_reply_without_outstanding_request_is_dropped() -> None:
    host = HostConnection()
    host.receive_data(encode_frame(0x82, 0, b""))
    assert host.next_event() is None
    assert host.stats["dropped_stale"] == 1


def test_same_seq_different_bytes_is_a_new_request() -> None:
    """A host restarted (seq back to 0) with another request: executed, not answered from cache."""
    dev = MiniDevice()
    transact(HostConnection(), dev, GetStatus())
    reply = transact(HostConnection(), dev, Hello())
    assert isinstance(reply.message, HelloReply)
    assert [type(m) for _, m in dev.executed] == [GetStatus, Hello]


def test_duplicate_of_an_older_request_is_not_detected() -> None:
    """Documented limit: only the previous request is cached (fine on an in-order link)."""
    dev = MiniDevice()
    host = HostConnection()
    _, first = host.send(Stop())
    host.receive_data(dev.receive(first))
    host.next_event()
    _, second = host.send(GetStatus())
    dev.receive(second)
    dev.receive(first)
    assert len(dev.executed) == 3


# ---------------------------------------------------------------------------------------------
# unknown / malformed / misdirected frames


def test_unknown_request_type_yields_event_with_seq() -> None:
    dev = DeviceConnection()
    dev.receive_data(encode_frame(0x42, 17, b"\x01\x02"))
    ev = dev.next_event()
    assert ev == Request(17, UnknownMessage(0x42, b"\x01\x02"))
    wire = dev.send_reply(17, Nak(ErrorCode.UNKNOWN_MESSAGE, "type 0x42"))
    host = HostConnection(first_seq=17)
    host.send(Hello())  # make seq 17 outstanding
    host.receive_data(wire)
    assert host.next_event() == Reply(17, Nak(ErrorCode.UNKNOWN_MESSAGE, "type 0x42"))
    assert dev.stats["unknown"] == 1


def test_malformed_request_yields_event_with_seq() -> None:
    dev = MiniDevice()
    _, payload = encode_message(Read(0, 1))
    back = dev.receive(encode_frame(0x09, 3, payload[:-1]))
    seq, msg = dev.executed[0]
    assert seq == 3 and isinstance(msg, MalformedMessage) and msg.type_byte == 0x09
    host = HostConnection(first_seq=3)
    host.send(Read(0, 1))
    host.receive_data(back)
    reply = host.next_event()
    assert reply.seq == 3 and reply.message.error is ErrorCode.MALFORMED
    assert dev.conn.stats["malformed"] == 1


def test_host_surfaces_unknown_and_malformed_replies() -> None:
    host = HostConnection()
    seq, _ = host.send(GetStatus())
    host.receive_data(encode_frame(0xFE, seq, b"future"))
    assert host.next_event() == Reply(seq, UnknownMessage(0xFE, b"future"))
    seq, _ = host.send(GetStatus())
    host.receive_data(encode_frame(0x84, seq, b"\x00" * 5))
    ev = host.next_event()
    assert ev.seq == seq and isinstance(ev.message, MalformedMessage) and "too short" in ev.message.reason
    assert host.stats["unknown"] == 1 and host.stats["malformed"] == 1


def test_echoed_frames_are_dropped_by_direction() -> None:
    host, dev = HostConnection(), DeviceConnection()
    seq, wire = host.send(GetStatus())
    host.receive_data(wire)  # our own request looped back
    assert host.next_event() is None and host.stats["wrong_direction"] == 1
    dev.receive_data(wire)
    req = dev.next_event()
    reply = dev.send_reply(req.seq, Status(DeviceState.IDLE, 0, 0, 0, 0, FaultCode.NONE, 0))
    dev.receive_data(reply)  # the device's own reply looped back: no Nak storm
    assert dev.next_event() is None and dev.stats["wrong_direction"] == 1
    assert dev.pending_output() == b""


# ---------------------------------------------------------------------------------------------
# API misuse -> LocalProtocolError


def test_host_misuse() -> None:
    host = HostConnection()
    with pytest.raises(LocalProtocolError):
        host.resend(0)
    with pytest.raises(LocalProtocolError):
        host.abandon(0)
    with pytest.raises(LocalProtocolError):
        host.send(Ack())  # a reply, not a request
    with pytest.raises(LocalProtocolError):
        host.send(UnknownMessage(0x42))
    with pytest.raises(LocalProtocolError):
        host.send(Configure(Wave.SINE, float("nan"), 1.0, 0.5, 1, 0, Setup.IDM))
    assert host.next_seq == 0 and host.outstanding is None  # failed sends consume no seq
    seq, _ = host.send(Hello())
    assert host.outstanding == seq and host.outstanding_request == Hello()
    with pytest.raises(LocalProtocolError):
        host.send(GetStatus())  # stop-and-wait
    with pytest.raises(LocalProtocolError):
        host.resend(seq + 1)
    for bad in (-1, 65536, True, "0"):
        with pytest.raises(LocalProtocolError):
            HostConnection(first_seq=bad)


def test_device_misuse() -> None:
    dev = DeviceConnection()
    with pytest.raises(LocalProtocolError):
        dev.send_reply(0, Ack())  # nothing in progress
    dev.receive_data(encode_frame(0x06, 5, b""))
    req = dev.next_event()
    assert dev.in_progress == 5
    dev.receive_data(encode_frame(0x06, 6, b""))
    with pytest.raises(LocalProtocolError):
        dev.next_event()  # answer seq 5 first
    with pytest.raises(LocalProtocolError):
        dev.send_reply(6, Ack())
    with pytest.raises(LocalProtocolError):
        dev.send_reply(5, GetStatus())  # a request, not a reply
    with pytest.raises(LocalProtocolError):
        dev.send_reply(5, Nak(ErrorCode.BUSY, "x" * 300))
    assert dev.in_progress == 5  # still owed: answer it properly
    dev.send_reply(req.seq, Nak(ErrorCode.BUSY, "running"))
    assert dev.in_progress is None
    assert dev.next_event() == Request(6, GetStatus())


# ---------------------------------------------------------------------------------------------
# property: a lossy, corrupting, in-order link with retransmission


def mangle(rng: random.Random, data: bytes) -> bytes | None:
    fate = rng.random()
    if fate < 0.55:
        return data
    if fate < 0.70:
        return None  # lost
    b = bytearray(data)
    if fate < 0.80 and len(b) > 2:
        b[rng.randrange(1, len(b) - 1)] ^= 1 << rng.randrange(8)
    elif fate < 0.88 and len(b) > 2:
        del b[rng.randrange(1, len(b) - 1)]
    elif fate < 0.94:
        cut = rng.randrange(len(b)) if b else 0
        b[cut:cut] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 6)))
    else:
        b = b[: rng.randrange(len(b))] if b else b
    return bytes(b)


@given(st.randoms(use_true_random=False), st.integers(3, 25), st.booleans())
@settings(max_examples=120, deadline=None)
def test_lossy_link_executes_each_request_at_most_once(rng: random.Random, n_requests: int, bytewise_sometimes) -> None:
    host = HostConnection(first_seq=rng.randrange(256))
    dev = DeviceConnection()
    executed: list[int] = []
    h2d: deque[bytes] = deque()
    d2h: deque[bytes] = deque()
    answered: dict[int, int] = {}  # request index -> number of replies the host accepted
    max_attempts = 6

    def run_device(data: bytes) -> None:
        chunks = [data[i : i + 1] for i in range(len(data))] if bytewise_sometimes and rng.random() < 0.2 else [data]
        for chunk in chunks:
            dev.receive_data(chunk)
            while (req := dev.next_event()) is not None:
                assert isinstance(req.message, Read)
                executed.append(req.message.start)
                d2h.append(dev.send_reply(req.seq, Data(req.message.start, (), b"")))
            out = dev.pending_output()
            if out:
                d2h.append(out)

    for index in range(n_requests):
        seq, wire = host.send(Read(index, 0))
        h2d.append(wire)
        attempts = 1
        for _step in range(60):
            action = rng.choice(("h2d", "h2d", "d2h", "d2h", "timeout"))
            if action == "h2d" and h2d:
                got = mangle(rng, h2d.popleft())
                if got is not None:
                    run_device(got)
            elif action == "d2h" and d2h:
                got = mangle(rng, d2h.popleft())
                if got is not None:
                    host.receive_data(got)
                    ev = host.next_event()
                    if ev is not None:
                        assert ev.seq == seq and ev.message == Data(index, (), b"")
                        answered[index] = answered.get(index, 0) + 1
                        assert host.next_event() is None
                        break
            elif action == "timeout":
                if attempts < max_attempts:
                    h2d.append(host.resend(seq))
                    attempts += 1
                else:
                    host.abandon(seq)
                    break
        else:
            host.abandon(seq)
    # drain the link intact: late copies must neither execute twice nor surface at the host
    while h2d or d2h:
        if h2d:
            run_device(h2d.popleft())
        if d2h:
            host.receive_data(d2h.popleft())
            assert host.next_event() is None
    assert len(executed) == len(set(executed)), executed  # never executed twice
    assert executed == sorted(executed)  # in order
    for index, count in answered.items():
        assert count == 1 and index in executed


def test_reply_carries_its_request_and_frames_from_host_counts_duplicates() -> None:
    host, dev = HostConnection(), MiniDevice()
    seq, wire = host.send(Read(0, 5))
    assert dev.conn.frames_from_host == 0
    dev.receive(wire)
    back = dev.receive(host.resend(seq))
    assert dev.conn.frames_from_host == 2 and len(dev.executed) == 1
    host.receive_data(back)
    reply = host.next_event()
    assert reply.request == Read(0, 5) and reply == Reply(seq, Data(0, (), b""))
