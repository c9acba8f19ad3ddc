"""Recovery from link corruption: time and retransmissions for 1 s of bench time (20,000
samples) with corrupt_rate 0, 0.001 and 0.01 (fraction of link bytes flipped, both ways), and
whether the recording is identical to the clean one.

    python benchmarks/fault_recovery.py [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from idmbench.recording import read_recording  # noqa: E402


def run(tmp: Path, rate: float, seed: int) -> dict:
    dev = tmp / f"c{rate}-{seed}.toml"
    dev.write_text(f"[faults]\ncorrupt_rate = {rate}\nlink_seed = {seed}\n")
    out = tmp / f"c{rate}-{seed}.csv"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "idmbench", "run", "--cycles", "300", "--hold", "0", "--device", str(dev),
                        "--out", str(out), "--json"], capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        return {"rate": rate, "ok": False, "error": r.stderr.strip()[-200:], "wall_s": dt}
    link = json.loads(r.stdout)["link"]
    return {"rate": rate, "ok": True, "wall_s": dt, "retransmissions": link["retransmissions"],
            "framing_errors": link["framing_errors"], "requests": link["requests"], "out": out}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        clean = run(tmp, 0.0, 0)
        ref = read_recording(clean["out"]).extra["word"]
        for rate in (0.0, 0.001, 0.01):
            res = [run(tmp, rate, seed) for seed in range(1, a.runs + 1)]
            same = all(r["ok"] and (read_recording(r["out"]).extra["word"] == ref).all() for r in res)
            rows.append({"corrupt_rate": rate, "runs": len(res), "all_ok": all(r["ok"] for r in res), "identical": same,
                         "median_wall_s": statistics.median(r["wall_s"] for r in res),
                         "median_retransmissions": statistics.median(r.get("retransmissions", 0) for r in res),
                         "median_framing_errors": statistics.median(r.get("framing_errors", 0) for r in res)})
    print("1 s of bench time (20,000 samples) over a pty, `idmbench run` end to end, median of", a.runs, "seeds")
    print("corrupt_rate  wall s  retransmissions  damaged frames  identical to clean")
    for r in rows:
        print(f"{r['corrupt_rate']:>12}  {r['median_wall_s']:6.2f}  {r['median_retransmissions']:15.0f}  "
              f"{r['median_framing_errors']:14.0f}  {r['identical']}")
    print(json.dumps({"benchmark": "fault_recovery", "rows": rows}))


if __name__ == "__main__":
    main()
