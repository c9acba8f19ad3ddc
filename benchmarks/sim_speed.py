"""``idmbench sim`` end to end against the plant kernel alone, linear and planar (not a test).

    python benchmarks/sim_speed.py [--cycles 3000] [--repeats 5] [--stages linear,planar]

300 Hz runs with ``--cycles 3000`` (10 s of bench time, 200,000+ ticks): the linear 100 V
sawtooth, the planar stage's ``--move +y``. Measured in one run, medians over the repeats:

* kernel: Plant.run (PlanarPlant.run) on the run's drive (the DA codes' volts), ticks/s;
* sim pipeline in process: simulate_request (drive codes, drive chain, plant, laser words,
  the CSV recording streamed to a new file, the summary) after the imports, ticks/s and its
  ratio to the kernel measured in the same repeat (interleaved);
* the command as a process, ``python -m idmbench sim --cycles N --out F`` (linear), wall time
  and ticks/s (interpreter start, imports and numba cache loads included), at N and 10 N cycles:
  wall = start-up + ticks / rate fitted through both, and the bench time from which the process
  reaches 70 % of the kernel's ticks/s.

Target (issue 14): sim end to end >= 70 % of the kernel's ticks/s. Last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from idmbench.experiment.bench import RunRequest, simulate_request  # noqa: E402
from idmbench.model.constants import FS_HZ  # noqa: E402
from idmbench.model.drive import codes_to_volts, da_codes  # noqa: E402

TARGET = 0.7


def _request(stage: str, cycles: int, out: Path) -> tuple[RunRequest, object, object]:
    """The run, its plant (at rest) and its drive in volts."""
    if stage == "planar":
        from idmbench.experiment.simulate import planar_bench_model
        from idmbench.model.planar_drive import pair_move, planar_da_codes

        req = RunRequest.for_planar(pair_move("+y", cycles=cycles, hold_s=0.005), device_file=None, out=str(out),
                                    plot=None)
        return req, planar_bench_model(req.profile).plant, codes_to_volts(planar_da_codes(req.spec, 0, None, FS_HZ))
    from idmbench.experiment.simulate import bench_model

    req = RunRequest.from_options(wave="sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95, cycles=cycles, hold_s=0.005,
                                  table_file=None, setup=None, device_file=None, out=str(out), plot=None)
    return req, bench_model(req.profile, req.setup).plant, codes_to_volts(da_codes(req.spec, 0, None, FS_HZ))


def in_process(stage: str, cycles: int, repeats: int, out: Path) -> dict:
    req, plant, volts = _request(stage, cycles, out)
    n = req.total_ticks
    simulate_request(req)  # warm: caches loaded, formatter compiled
    kernel, pipe, ratio = [], [], []
    for _ in range(repeats):
        plant.reset()
        t = time.perf_counter()
        plant.run(volts)
        kernel.append(time.perf_counter() - t)
        out.unlink()  # a new file each time: freeing the last one's blocks is not the sim's work
        t = time.perf_counter()
        simulate_request(req)
        pipe.append(time.perf_counter() - t)
        ratio.append(kernel[-1] / pipe[-1])
    med = statistics.median
    return {"ticks": n, "kernel_ticks_per_s": n / med(kernel), "pipeline_ticks_per_s": n / med(pipe),
            "pipeline_vs_kernel": med(ratio), "csv_mb": out.stat().st_size / 1e6}


def process_wall(cycles: int, out: Path, repeats: int) -> float:
    walls = []
    for _ in range(repeats):
        out.unlink(missing_ok=True)
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "idmbench", "sim", "--cycles", str(cycles), "--out", str(out), "--json"],
                       cwd=ROOT, check=True, capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
        walls.append(time.perf_counter() - t)
    return statistics.median(walls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--stages", default="linear,planar")
    args = ap.parse_args()
    res: dict = {"cycles": args.cycles, "load_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim.csv"
        for stage in args.stages.split(","):
            res[stage] = in_process(stage, args.cycles, args.repeats, out)
        if "linear" in res:
            lin = res["linear"]
            n1, n2 = lin["ticks"], RunRequest.from_options(
                wave="sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95, cycles=10 * args.cycles, hold_s=0.005,
                table_file=None, setup=None, device_file=None, out=None, plot=None).total_ticks
            reps = max(3, args.repeats // 2)
            w1, w2 = process_wall(args.cycles, out, reps), process_wall(10 * args.cycles, out, reps)
            per_tick = (w2 - w1) / (n2 - n1)
            startup = w1 - per_tick * n1
            slack = 1.0 / (TARGET * lin["kernel_ticks_per_s"]) - per_tick  # s a tick left for the start-up
            n70 = startup / slack if slack > 0 else float("inf")
            res["process"] = {"wall_s": w1, "ticks_per_s": n1 / w1, "vs_kernel": n1 / w1 / lin["kernel_ticks_per_s"],
                              "wall_10x_s": w2, "ticks_per_s_10x": n2 / w2, "vs_kernel_10x": n2 / w2 / lin["kernel_ticks_per_s"],
                              "startup_s": startup, "streaming_ticks_per_s": 1.0 / per_tick,
                              "bench_s_for_target": n70 / FS_HZ}
    res["load_after"] = os.getloadavg()[0]
    print(f"sim, 300 Hz, {args.cycles} cycles ({args.cycles / 300:.0f} s of bench time), median of {args.repeats}, "
          f"load average {res['load_before']:.2f} -> {res['load_after']:.2f}")
    for stage in ("linear", "planar"):
        if stage in res:
            r = res[stage]
            print(f"  {stage:7s} kernel                    {r['kernel_ticks_per_s']:12,.0f} ticks/s  ({r['ticks']:,} ticks)")
            print(f"  {stage:7s} sim pipeline in process   {r['pipeline_ticks_per_s']:12,.0f} ticks/s "
                  f"= {r['pipeline_vs_kernel']:.0%} of the kernel (CSV {r['csv_mb']:.1f} MB)")
    if "process" in res:
        p = res["process"]
        print(f"  python -m idmbench sim, {args.cycles} cycles    {p['ticks_per_s']:12,.0f} ticks/s = {p['vs_kernel']:.0%} "
              f"({p['wall_s']:.2f} s wall)")
        print(f"  python -m idmbench sim, {10 * args.cycles} cycles   {p['ticks_per_s_10x']:12,.0f} ticks/s = "
              f"{p['vs_kernel_10x']:.0%} ({p['wall_10x_s']:.2f} s wall)")
        print(f"  fit: start-up {p['startup_s']:.2f} s + ticks / {p['streaming_ticks_per_s']:,.0f} ticks/s; "
              f"the process reaches {TARGET:.0%} of the kernel from {p['bench_s_for_target']:.0f} s of bench time")
    for stage in ("linear", "planar"):
        if stage in res:
            ok = res[stage]["pipeline_vs_kernel"] >= TARGET
            print(f"target {stage} pipeline >= {TARGET:.0%} of the kernel: {'met' if ok else 'NOT met'}")
    print(json.dumps({"benchmark": "sim_speed", **res}))


if __name__ == "__main__":
    main()
