"""Short profile of the stateful link fuzz (tests/protocol_fuzz.py): 15 sessions of 30 steps,
a few seconds. It finds a host that accepts stale replies and a device without its duplicate
cache within this budget. The long profile is benchmarks/protocol_fuzz.py."""

from hypothesis import HealthCheck, settings

from protocol_fuzz import LinkFuzz

TestLinkFuzz = LinkFuzz.TestCase
TestLinkFuzz.settings = settings(max_examples=15, stateful_step_count=30, deadline=None, derandomize=True,
                                 suppress_health_check=[HealthCheck.too_slow], database=None)
