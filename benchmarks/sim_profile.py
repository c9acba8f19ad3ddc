"""Where ``idmbench sim``'s time goes, stage by stage and thread by thread (not a test).

    python benchmarks/sim_profile.py [--cycles 3000] [--repeats 3] [--stage linear|planar]

Runs simulate_request (the 300 Hz run of benchmarks/sim_speed.py, to a new CSV each time) with
its stages timed in place: building the model, the drive codes (prefetch thread), the plant
kernel (main thread), the laser's counts and formatting and writing the CSV (recording
thread), finalize, the summary.
Per stage: calls, wall time and CPU time of the thread that ran it, totals of the last repeat;
then the pipeline's wall time against the sum of the main thread's plant calls (the critical
path). CPU times show the work; wall times also the waits (other processes, the disk).
Last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import idmbench._csvfmt as csvfmt  # noqa: E402
import idmbench.experiment.bench as bench  # noqa: E402
import idmbench.experiment.simulate as simulate  # noqa: E402
import idmbench.recording as recording  # noqa: E402

EVENTS: list[tuple[str, str, float, float]] = []


def timed(owner, name: str, label: str) -> None:
    """Replace owner.name by a wrapper recording (label, thread, wall s, thread CPU s)."""
    f = getattr(owner, name)

    def wrapper(*a, **k):
        t, c = time.perf_counter(), time.thread_time()
        try:
            return f(*a, **k)
        finally:
            EVENTS.append((label, threading.current_thread().name, time.perf_counter() - t, time.thread_time() - c))

    setattr(owner, name, wrapper)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stage", choices=("linear", "planar"), default="linear")
    args = ap.parse_args()
    planar = args.stage == "planar"
    timed(simulate, "planar_bench_model" if planar else "bench_model", "build the model")
    if not planar:
        timed(simulate, "da_codes", "drive codes")
    if planar:
        from idmbench.model import planar_drive

        timed(planar_drive, "planar_da_codes", "drive codes")
        from idmbench.model.planar_bench import PlanarBenchModel as bench_cls
        from idmbench.model.planar_plant import PlanarPlant as plant_cls
    else:
        from idmbench.model.bench import BenchModel as bench_cls
        from idmbench.model.plant import Plant as plant_cls
    timed(plant_cls, "run", "plant kernel")
    timed(bench_cls, "sense", "laser (counts)")
    timed(csvfmt.RowFormatter, "format", "CSV format")
    timed(recording._CsvSink, "write", "CSV format + write")
    timed(recording.RecordingWriter, "__init__", "writer start")
    timed(recording.RecordingWriter, "finalize", "finalize")
    timed(bench, "summarize_samples", "summary")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim.csv"
        if planar:
            from idmbench.model.planar_drive import pair_move

            req = bench.RunRequest.for_planar(pair_move("+y", cycles=args.cycles, hold_s=0.005), device_file=None,
                                              out=str(out), plot=None)
        else:
            req = bench.RunRequest.from_options(wave="sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95,
                                                cycles=args.cycles, hold_s=0.005, table_file=None, setup=None,
                                                device_file=None, out=str(out), plot=None)
        bench.simulate_request(req)  # warm
        for _ in range(args.repeats):
            out.unlink()
            EVENTS.clear()
            t = time.perf_counter()
            bench.simulate_request(req)
            wall = time.perf_counter() - t
    rows: dict[tuple[str, str], list] = {}
    for label, thread, w, c in EVENTS:
        r = rows.setdefault((label, thread), [0, 0.0, 0.0])
        r[0] += 1
        r[1] += w
        r[2] += c
    plant_wall = sum(r[1] for (label, _), r in rows.items() if label == "plant kernel")
    print(f"sim {args.stage}, {args.cycles} cycles ({req.total_ticks:,} ticks), last of {args.repeats} repeats, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"  {'stage':20s} {'thread':16s} {'calls':>5s} {'wall ms':>8s} {'CPU ms':>8s}")
    for (label, thread), (k, w, c) in rows.items():
        print(f"  {label:20s} {thread:16s} {k:5d} {w * 1e3:8.1f} {c * 1e3:8.1f}")
    print(f"  pipeline wall {wall * 1e3:.1f} ms; the plant's calls {plant_wall * 1e3:.1f} ms of it "
          f"({plant_wall / wall:.0%}: the critical path's share)")
    print(json.dumps({"benchmark": "sim_profile", "stage": args.stage, "ticks": req.total_ticks, "wall_s": wall,
                      "stages": [{"stage": lb, "thread": th, "calls": k, "wall_s": w, "cpu_s": c}
                                 for (lb, th), (k, w, c) in rows.items()]}))


if __name__ == "__main__":
    main()
