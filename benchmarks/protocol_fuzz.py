"""Long profile of the stateful link fuzz (tests/protocol_fuzz.py): random request sessions
between the real BenchClient and a firmware_sim DeviceSession over a simulated link that
corrupts, drops, duplicates, truncates and delays bytes. Reports the steps explored.

    nice python benchmarks/protocol_fuzz.py [--examples 400] [--steps 60]

Each call explores new random sessions (hypothesis, not derandomised); a counterexample found
is shrunk and printed, and the exit code is 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from hypothesis import HealthCheck, Phase, settings  # noqa: E402
from hypothesis.stateful import run_state_machine_as_test  # noqa: E402

from protocol_fuzz import LinkFuzz  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--examples", type=int, default=400, help="host sessions")
    ap.add_argument("--steps", type=int, default=60, help="max steps per session")
    a = ap.parse_args()
    s = settings(max_examples=a.examples, stateful_step_count=a.steps, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck), phases=[Phase.generate, Phase.shrink])
    t0 = time.perf_counter()
    ok, error = True, None
    try:
        run_state_machine_as_test(LinkFuzz, settings=s)
    except Exception as exc:  # a found counterexample: report it
        ok, error = False, f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    t = LinkFuzz.totals
    print(f"stateful link fuzz: {a.examples} sessions of <= {a.steps} steps in {wall:.1f} s: {t['steps']} steps, "
          f"{t['requests']} requests, {t['accepted']} replies accepted, {t['retransmissions']} retransmissions, "
          f"{t['executed']} requests executed by the device; {'no invariant broken' if ok else 'FAILED: ' + error}")
    print(json.dumps({"benchmark": "protocol_fuzz", "ok": ok, "wall_s": wall, **t, "error": error}))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
