"""Recovery from link faults: `idmbench run` of 1 s of bench time (20,000 samples) over a pty
with bytes corrupted or dropped (both ways, seeded by link_seed), against the clean run.

For every run: identical (all rows equal the clean run's), a clear error (exit 1, one line,
and the rows it kept are exactly the clean run's first rows), or WRONG (any row that differs,
or a traceback). The target: identical on every seed at corrupt_rate 0.01 and drop_rate 0.01,
identical or a clear error at 0.05, never a wrong row.

    nice python benchmarks/fault_recovery.py [--seeds 20] [--seeds-high 5] [--jobs 6]

Runs are mostly waiting for retransmission timers, so several run side by side (--jobs).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from idmbench.recording import read_recording  # noqa: E402


def run(tmp: Path, kind: str, rate: float, seed: int, retry: bool = True) -> dict:
    """One `idmbench run`; retried once if the emulator did not start in time (a loaded machine:
    that is the start-up, not the link under test; the retry is reported)."""
    res = _run_once(tmp, kind, rate, seed)
    if retry and not res["ok"] and "did not become ready" in res["error"]:
        time.sleep(5)
        res = {**_run_once(tmp, kind, rate, seed), "retried": True}
    return res


def _run_once(tmp: Path, kind: str, rate: float, seed: int) -> dict:
    name = f"{kind}{rate}-{seed}"
    dev = tmp / f"{name}.toml"
    dev.write_text(f"[faults]\n{kind}_rate = {rate}\nlink_seed = {seed}\n" if rate else "")
    out = tmp / f"{name}.csv"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "idmbench", "run", "--cycles", "300", "--hold", "0", "--device", str(dev),
                        "--out", str(out), "--json"], capture_output=True, text=True, cwd=ROOT, timeout=3600)
    res = {"kind": kind, "rate": rate, "seed": seed, "wall_s": time.perf_counter() - t0, "rc": r.returncode}
    if r.returncode == 0:
        link = json.loads(r.stdout)["link"]
        res.update(ok=True, retransmissions=link["retransmissions"], framing_errors=link["framing_errors"], out=out)
    else:
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        partial = Path(str(out) + ".partial")
        res.update(ok=False, error=lines[-1] if lines else "", clear=len(lines) == 1 and "Traceback" not in r.stderr,
                   out=partial if partial.exists() else None)
    return res


def verdict(res: dict, ref: np.ndarray) -> str:
    words = read_recording(res["out"]).extra["word"] if res.get("out") else np.zeros(0, np.uint32)
    if res["ok"]:
        return "identical" if len(words) == len(ref) and (words == ref).all() else "WRONG"
    if res["clear"] and len(words) <= len(ref) and (words == ref[: len(words)]).all():
        return "clear error"
    return "WRONG"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20, help="link seeds at the 1 %% rates")
    ap.add_argument("--seeds-high", type=int, default=5, help="link seeds at corrupt_rate 0.05")
    ap.add_argument("--jobs", type=int, default=6, help="runs side by side")
    ap.add_argument("--only", default=None, help="just these cases, e.g. corrupt:0.01:10,drop:0.01:11")
    a = ap.parse_args()
    cases = [("corrupt", 0.001, s) for s in range(1, 4)]
    cases += [(k, 0.01, s) for k in ("corrupt", "drop") for s in range(1, a.seeds + 1)]
    cases += [("corrupt", 0.05, s) for s in range(1, a.seeds_high + 1)]
    if a.only:
        cases = [(k, float(r), int(s)) for k, r, s in (c.split(":") for c in a.only.split(","))]
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        clean = run(tmp, "corrupt", 0.0, 0)
        assert clean["ok"], clean
        ref = read_recording(clean["out"]).extra["word"]
        with ThreadPoolExecutor(a.jobs) as pool:
            results = list(pool.map(lambda c: run(tmp, *c), cases))
        for r in results:
            r["verdict"] = verdict(r, ref)
    rows = []
    for key in dict.fromkeys((r["kind"], r["rate"]) for r in results):
        rs = [r for r in results if (r["kind"], r["rate"]) == key]
        ok = [r for r in rs if r["ok"]]
        rows.append({"fault": f"{key[0]}_rate", "rate": key[1], "runs": len(rs),
                     "identical": sum(r["verdict"] == "identical" for r in rs),
                     "clear_errors": sum(r["verdict"] == "clear error" for r in rs),
                     "wrong": sum(r["verdict"] == "WRONG" for r in rs),
                     "median_wall_s": statistics.median(r["wall_s"] for r in rs),
                     "median_retransmissions": statistics.median(r["retransmissions"] for r in ok) if ok else None,
                     "retried_startups": sum(bool(r.get("retried")) for r in rs),
                     "errors": sorted({r["error"][:100] for r in rs if not r["ok"]})})
    print(f"1 s of bench time (20,000 samples) over a pty, `idmbench run` end to end; clean run {clean['wall_s']:.2f} s")
    print("fault            rate  runs  identical  clear error  WRONG  median wall s  median retransmissions")
    for r in rows:
        retx = "-" if r["median_retransmissions"] is None else f"{r['median_retransmissions']:.0f}"
        print(f"{r['fault']:<14} {r['rate']:>6}  {r['runs']:>4}  {r['identical']:>9}  {r['clear_errors']:>11}  {r['wrong']:>5}  "
              f"{r['median_wall_s']:>13.1f}  {retx:>22}")
        for e in r["errors"]:
            print(f"    error: {e}")
    print(json.dumps({"benchmark": "fault_recovery", "clean_wall_s": clean["wall_s"], "rows": rows,
                      "runs": [{k: v for k, v in r.items() if k != "out"} for r in results]}))
    sys.exit(0 if all(r["wrong"] == 0 for r in rows) else 1)


if __name__ == "__main__":
    main()
