"""Stateful fuzz of the link: a hypothesis RuleBasedStateMachine drives the real BenchClient
(over the sans-I/O HostConnection) and a real firmware_sim DeviceSession (behind a
DeviceConnection) through random requests, while the simulated link (tests/linksim.py)
corrupts, drops, duplicates, truncates and delays bytes, in virtual time.

Invariants checked after every request:

* every reply the host accepts is the reply the device produced when it executed *that*
  request (same seq, same request, same reply); a Data reply holds the samples asked for;
* no request is executed twice by the device (Start, Configure, UploadTable must run once);
* every request returns or fails with one clear error (DeviceRefused, LinkTimeout/LinkNoisy)
  within a bounded virtual time.

``LinkFuzz.TestCase`` runs it under pytest (tests/test_protocol_fuzz.py, a short profile);
benchmarks/protocol_fuzz.py runs a long profile and reports the steps explored.
"""

from __future__ import annotations

from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from idmbench import client as client_mod
from idmbench.client import RTO_MAX_S, BenchClient
from idmbench.errors import BenchFault, DeviceRefused, LinkTimeout
from idmbench.experiment.runner import run_on_bench
from idmbench.model.drive import WaveSpec
from idmbench.protocol.errors import LocalProtocolError
from idmbench.protocol import (
    MAX_WIRE_FRAME,
    ClearFault,
    Configure,
    Data,
    GetStatus,
    Hello,
    Read,
    Reset,
    Setup,
    Start,
    Stop,
    UploadTable,
    Wave,
)

from linksim import Faults, SimDevice, SimTransport

RUN_ONCE = (Start, Configure, UploadTable, Reset, ClearFault)
_CLEAN: dict[int, object] = {}


def _clean_run(cycles: int):
    """Samples of the same run over a perfect link (the emulator re-seeds its noise at Start)."""
    if cycles not in _CLEAN:
        tr = SimTransport(SimDevice(), Faults(), Faults(), seed=0)
        spec = WaveSpec("sawtooth", 100, 300, 0.95, cycles, hold_s=0.001)
        _CLEAN[cycles] = run_on_bench(BenchClient(tr, clock=tr.clock), spec, "idm").words
    return _CLEAN[cycles]
BYTES_PER_S = 200_000.0
MAX_DELAY_S = 0.3

faults = st.builds(
    Faults,
    corrupt=st.sampled_from([0.0, 0.0, 0.001, 0.01, 0.03]),
    drop=st.sampled_from([0.0, 0.0, 0.001, 0.01]),
    dup=st.sampled_from([0.0, 0.05, 0.3]),
    truncate=st.sampled_from([0.0, 0.02, 0.2]),
    delay_s=st.sampled_from([(0.0005, 0.0005), (0.0, 0.01), (0.0, 0.12), (0.05, MAX_DELAY_S)]),
)

configures = st.builds(
    Configure,
    wave=st.sampled_from(list(Wave)),
    amp_v=st.sampled_from([0.0, 40.0, 100.0, 150.0, float("nan")]),
    freq_hz=st.sampled_from([50.0, 300.0, 1000.0, 0.0, 9000.0]),
    duty=st.sampled_from([0.05, 0.5, 0.95, 1.2]),
    cycles=st.integers(0, 40),
    hold_ticks=st.integers(0, 400),
    setup=st.sampled_from(list(Setup)),
)


class LinkFuzz(RuleBasedStateMachine):
    """One host session against one emulated device on a faulty link."""

    def __init__(self) -> None:
        super().__init__()
        self.device = SimDevice()
        self.transport: SimTransport | None = None
        self.client: BenchClient | None = None
        self.sent: list[tuple[int, object]] = []  # (seq, request) of every request the host made
        self.samples_seen = 0
        self.requests = 0
        self.accepted = 0

    @initialize(h2d=faults, d2h=faults, seed=st.integers(0, 2**32 - 1))
    def connect(self, h2d: Faults, d2h: Faults, seed: int) -> None:
        self.transport = SimTransport(self.device, h2d, d2h, seed, bytes_per_s=BYTES_PER_S)
        self.client = BenchClient(self.transport, clock=self.transport.clock)
        send = self.client.conn.send

        def logged_send(msg):  # every request the host puts on the link, whoever sends it
            seq, wire = send(msg)
            self.sent.append((seq, msg))
            return seq, wire

        self.client.conn.send = logged_send
        self._request(Hello())

    # -- the one place requests go through ------------------------------------------------
    def _request(self, msg):
        client, clock = self.client, self.transport.clock
        seq = client.conn.next_seq
        t0 = clock.now
        self.requests += 1
        reply = None
        try:
            reply = client.request(msg)
        except LocalProtocolError:  # the host refuses to encode it (NaN, out of range): nothing sent
            assert client.conn.next_seq == seq and client.conn.outstanding is None
            return None
        except DeviceRefused:
            reply = "nak"
        except LinkTimeout:  # and LinkNoisy: a clear failure, the slot is free again
            pass
        elapsed = clock.now - t0
        # bounded: every attempt waits at most RTO_MAX (+ one longest frame arriving, + link delay)
        attempt_s = RTO_MAX_S + MAX_WIRE_FRAME / BYTES_PER_S + MAX_DELAY_S
        bound = (client_mod.MAX_RETRANSMISSIONS + client_mod.MAX_STALL_PROBES + 2) * attempt_s
        assert elapsed <= bound, f"{type(msg).__name__} took {elapsed:.1f} s of link time (bound {bound:.0f} s)"
        assert client.conn.outstanding is None
        if reply is not None:
            self.accepted += 1
            self._check_reply(seq, msg, reply)
        return reply

    def _check_reply(self, seq: int, msg, reply) -> None:
        done = [(m, r) for s, m, r in self.device.executed if s == seq]
        assert len(done) == 1, f"seq {seq} executed {len(done)} times"
        dev_msg, dev_reply = done[0]
        assert dev_msg == msg, f"seq {seq}: host sent {msg!r}, device executed {dev_msg!r}"
        if reply == "nak":
            assert type(dev_reply).__name__ == "Nak"
        else:
            assert reply == dev_reply, f"seq {seq}: host accepted {reply!r}, device answered {dev_reply!r}"
        if isinstance(msg, Read) and isinstance(reply, Data):
            assert reply.start == msg.start and len(reply.words) <= msg.max_count

    # -- rules ------------------------------------------------------------------------------
    @rule()
    def status(self) -> None:
        self._request(GetStatus())

    @rule()
    def hello(self) -> None:
        self._request(Hello())

    @rule(msg=configures)
    def configure(self, msg: Configure) -> None:
        self._request(msg)

    @rule(offset=st.sampled_from([0, 0, 16, 4096]), n=st.integers(1, 600))
    def upload(self, offset: int, n: int) -> None:
        self._request(UploadTable(offset=offset, codes=bytes((i * 7) & 0xFF for i in range(n))))

    @rule()
    def start(self) -> None:
        self._request(Start())

    @rule()
    def stop(self) -> None:
        self._request(Stop())

    @rule()
    def clear_fault(self) -> None:
        self._request(ClearFault())

    @rule()
    def reset(self) -> None:
        self._request(Reset())

    @rule(back=st.integers(0, 50), count=st.sampled_from([1, 4, 100, 1600, 5000]))
    def read(self, back: int, count: int) -> None:
        reply = self._request(Read(start=max(0, self.samples_seen - back), max_count=count))
        if isinstance(reply, Data):
            self.samples_seen = max(self.samples_seen, reply.start + len(reply.words))

    @rule(cycles=st.sampled_from([1, 3]))
    def whole_run(self, cycles: int) -> None:
        """A whole run (configure, start, stream, status) finishes with the clean run's samples
        or fails with one clear error, in bounded link time."""
        spec = WaveSpec("sawtooth", 100, 300, 0.95, cycles, hold_s=0.001)
        t0 = self.transport.clock.now
        try:
            words = run_on_bench(self.client, spec, "idm").words
        except (LinkTimeout, DeviceRefused, BenchFault):  # clear failures; a protocol error is not one
            words = None
        assert self.transport.clock.now - t0 < 2000, "a short run took too long"
        if words is not None:
            ref = _clean_run(cycles)
            assert len(words) == len(ref) and (words == ref).all(), "a run over the faulty link recorded other samples"

    @rule(h2d=faults, d2h=faults)
    def change_link(self, h2d: Faults, d2h: Faults) -> None:
        self.transport.h2d.faults = h2d
        self.transport.d2h.faults = d2h

    @precondition(lambda self: self.transport is not None)
    @rule(dt=st.sampled_from([0.001, 0.05, 0.5]))
    def idle(self, dt: float) -> None:
        """The host does nothing for a while: late replies land and are dropped as stale."""
        data = self.transport.read_some(dt)
        if data:
            self.client.conn.receive_data(data)
            assert self.client.conn.next_event() is None  # nothing is outstanding: all stale

    # -- invariants --------------------------------------------------------------------------
    totals = {"steps": 0, "requests": 0, "accepted": 0, "retransmissions": 0, "executed": 0}
    """Across all machines run in this process (benchmarks/protocol_fuzz.py reports them)."""

    @invariant()
    def count_step(self) -> None:
        LinkFuzz.totals["steps"] += 1

    def teardown(self) -> None:
        t = LinkFuzz.totals
        t["requests"] += self.requests
        t["accepted"] += self.accepted
        t["executed"] += len(self.device.executed)
        if self.client is not None:
            t["retransmissions"] += self.client.stats.retransmissions

    @invariant()
    def nothing_executed_twice(self) -> None:
        seqs = [s for s, _, _ in self.device.executed]
        assert len(seqs) == len(set(seqs)), "a request was executed twice"
        once = [s for s, m, _ in self.device.executed if isinstance(m, RUN_ONCE)]
        assert len(once) == len(set(once))

    @invariant()
    def device_executed_only_what_was_sent(self) -> None:
        sent = dict(self.sent)
        for s, m, _ in self.device.executed:
            assert sent.get(s) == m, f"device executed {m!r} as seq {s}, never sent so"
