"""The client's stall detection and retransmission timer on a simulated link (virtual time,
deterministic: tests/linksim.py).

Issue 13's bug, reproduced: at 1 % of bytes corrupted both ways about 20 % of the host's 22-byte
requests reach the device damaged; the device rightly ignores them. Six or seven in a row (the
RTO backs off to 0.2 s) mean a second without a byte from a live device, and the old rule
("nothing for stall_s = 1 s: stalled") gave up mid-run. The client now also asks for enough
silent attempts in a row that a live device on the measured link would have answered one.
"""

from __future__ import annotations

import numpy as np
import pytest

import idmbench.client as client_mod
from idmbench.client import BenchClient
from idmbench.errors import LinkTimeout
from idmbench.experiment.runner import run_on_bench
from idmbench.model.drive import WaveSpec
from idmbench.protocol import Read

from linksim import Faults, SimDevice, SimTransport

ONE_SECOND = WaveSpec("sawtooth", 100, 300, 0.95, 300)


@pytest.fixture(scope="module")
def clean_words() -> np.ndarray:
    tr = SimTransport(SimDevice(), Faults(), Faults(), seed=0)
    return run_on_bench(BenchClient(tr, clock=tr.clock), ONE_SECOND, "idm").words


def _noisy_run(seed: int):
    tr = SimTransport(SimDevice(), Faults(corrupt=0.01), Faults(corrupt=0.01), seed=seed)
    client = BenchClient(tr, clock=tr.clock)
    return run_on_bench(client, ONE_SECOND, "idm"), client


def test_old_stall_rule_gives_up_on_a_live_device_at_1_percent(monkeypatch):
    # STALL_FALSE_ALARM = 1 turns the probe count off: silence for stall_s alone, the old rule
    monkeypatch.setattr(client_mod, "STALL_FALSE_ALARM", 1.0)
    with pytest.raises(LinkTimeout, match="no answer"):
        _noisy_run(3)


def test_measured_stall_rule_finishes_identical_at_1_percent(clean_words):
    out, client = _noisy_run(3)
    assert client.stats.retransmissions > 1000  # the faults really hit
    assert len(out.words) == len(clean_words) and (out.words == clean_words).all()
    assert 0.1 < client.silent_fraction < 0.35 and client.stall_probes >= 10


def test_dead_device_on_a_clean_link_is_noticed_after_stall_s():
    tr = SimTransport(SimDevice(), Faults(), Faults(), seed=0)
    client = BenchClient(tr, clock=tr.clock)
    client.hello()
    for _ in range(30):
        client.status()
    tr.h2d.faults.drop = 1.0  # from now on nothing reaches the device
    t0 = tr.clock.now
    with pytest.raises(LinkTimeout):
        client.status()
    assert 1.0 <= tr.clock.now - t0 < 1.3


def test_dead_device_on_a_noisy_link_is_noticed_in_bounded_time():
    tr = SimTransport(SimDevice(), Faults(corrupt=0.01), Faults(corrupt=0.01), seed=5)
    client = BenchClient(tr, clock=tr.clock)
    client.hello()
    for _ in range(300):
        client.status()
    tr.h2d.faults.drop = 1.0
    t0 = tr.clock.now
    with pytest.raises(LinkTimeout, match="attempts"):
        client.status()
    assert tr.clock.now - t0 < 0.35 + 0.2 * client.stall_probes


def test_hopeless_link_is_a_clear_error_not_a_crawl():
    tr = SimTransport(SimDevice(), Faults(corrupt=0.05), Faults(corrupt=0.05), seed=3)
    client = BenchClient(tr, clock=tr.clock)
    # LinkNoisy (a subclass) once the host has seen the damage, or a stall if at the start of
    # the session no byte at all came back: one clear error either way, within a bounded time
    with pytest.raises(LinkTimeout, match="too noisy|no answer"):
        run_on_bench(client, ONE_SECOND, "idm")
    assert tr.clock.now < 120


def test_long_reply_arriving_slowly_is_not_retransmitted():
    # 50 kB/s: a full 1600-sample Data reply (~8 kB) takes 0.16 s, longer than any RTO
    tr = SimTransport(SimDevice(), Faults(), Faults(), seed=0, bytes_per_s=50_000)
    client = BenchClient(tr, clock=tr.clock)
    run_on_bench(client, WaveSpec("sawtooth", 100, 300, 0.95, 60), "idm")
    assert client.stats.retransmissions == 0


def test_old_timer_retransmits_a_long_reply_in_flight(monkeypatch):
    # without the restart (at most 0 bytes may extend the wait) the same run retransmits
    monkeypatch.setattr(client_mod, "MAX_WIRE_FRAME", 0)
    tr = SimTransport(SimDevice(), Faults(), Faults(), seed=0, bytes_per_s=50_000)
    client = BenchClient(tr, clock=tr.clock)
    run_on_bench(client, WaveSpec("sawtooth", 100, 300, 0.95, 60), "idm")
    assert client.stats.retransmissions > 0


def test_reply_with_other_samples_than_asked_is_refused():
    from idmbench.errors import LinkError
    from idmbench.protocol import Data

    with pytest.raises(LinkError, match="protocol error"):
        BenchClient._check_answers(Read(start=100, max_count=4), Data(start=96, words=(1, 2, 3, 4), codes=b"\0\0\0\0"))
    BenchClient._check_answers(Read(start=100, max_count=4), Data(start=100, words=(1, 2), codes=b"\0\0"))
    from idmbench.protocol import Ack, Stop

    with pytest.raises(LinkError, match="expected Data"):
        BenchClient._check_answers(Read(start=100, max_count=4), Ack())
    BenchClient._check_answers(Stop(), Ack())
