"""A term outside the library, discovered (issue 12 items 4 and 7), and PySINDy on the same data.

Each case hides physics no library member has, in the independent foreign simulator
(tests/foreign_sim.py, the user's 10 recordings of issue 12, nuisance k 1.04e7 N/m, c 195 N s/m,
mu 0.31, 2 nm noise) or in our emulator (its floor_vibration, the characterisation plan):

* ``waviness``: friction varying along the guide, mu(x) = mu (1 + 0.1 sin(2 pi x / 10 um));
* ``floor``: a floor vibration, the base accelerating 0.3 m/s^2 at 120 Hz (both masses feel
  it), each recording at its own phase;
* ``detent``: a force periodic along the guide, -0.01 N sin(2 pi x / 8 um);
* ``sensor``: our emulator's floor_vibration, 20 nm at 47 Hz on the measured position.

``idmbench diagnose`` runs on the recordings (by default with the library's candidates skipped,
``--full`` runs them first, as a user's diagnose does: they cannot explain, so the verdict is
``unexplained`` and the discovery runs either way). PySINDy (pysindy, the reference of what a
user would otherwise try) is fitted on the same IDM recordings: the state (x, v) with v by its
smoothed finite difference, the drive u as its input, x in um and t in ms so the coefficients
are well scaled, STLSQ threshold 0.05; once with a generic library (polynomials of degree 2 in
x, v, u plus sign(v), v|v|) and once with an *oracle* library that also holds the hidden term's
exact basis (its true wavelength or frequency, which the user would not know). Scored: the
equation for dv/dt (its number of terms, and the hidden basis' coefficient), the held-out R^2
of the derivatives on the long recording (fitted on the others), and the rms of x re-simulated
by the learned equations (RK4 on the sample grid) over the first 20 ms of the forward 100 V run.

    nice -n 10 python benchmarks/diagnose_discover.py [--cases waviness,floor,detent,sensor] [--full] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import numpy as np  # noqa: E402

from foreign_sim import ForeignBench, user_set  # noqa: E402
from idmbench.diagnose.engine import diagnose  # noqa: E402

NUISANCE = dict(k=1.04e7, c=195.0, mu=0.31)
CASES = {
    "waviness": ("mu(x) = mu (1 + 0.1 sin(2 pi x / 10 um))", {"guide_waviness": {"a": 0.1, "lambda_m": 10e-6}}),
    "floor": ("floor 0.3 m/s^2 at 120 Hz, random phase", {"floor_vibration": {"accel_m_s2": 0.3, "freq_hz": 120.0}}),
    "detent": ("F = -0.01 N sin(2 pi x / 8 um)", {"detent": {"F_N": 0.01, "lambda_m": 8e-6}}),
    "sensor": ("emulator: 20 nm at 47 Hz on the sensor", None),
}
TRUTH = {"waviness": "-0.365 (-mu N a / M)", "floor": "- (phase per recording)", "detent": "-0.040 (-F / M)", "sensor": "- (not a force)"}
"""The hidden basis' true coefficient in dv/dt, um/ms^2 (= m/s^2)."""
ORACLE = {"waviness": ("sign_v_sin_x", 10.0), "floor": ("sin_t", 120.0), "detent": ("sin_x", 8.0), "sensor": ("sin_t", 47.0)}


def recordings(case: str):
    if case == "sensor":
        from idmbench.experiment.characterize import PLAN
        from idmbench.experiment.plan import record_on_model
        from idmbench.model.profile import parse_profile

        text = "[plant]\nk = 1.04e7\nc = 195\nmu = 0.31\n[effects.floor_vibration]\namplitude_m = 2e-8\nfreq_hz = 47.0\n"
        return record_on_model(parse_profile(text), PLAN)
    return user_set(ForeignBench(**NUISANCE, effects=CASES[case][1]))


def sindy(recs, case: str, oracle: bool) -> dict:
    """PySINDy on the IDM recordings (see the module docstring)."""
    import pysindy as ps

    idm = [r for r in recs if r.meta.get("setup") == "idm"]
    dt = 1e3 / 20000.0  # ms
    diff = ps.SmoothedFiniteDifference()
    xs, us = [], []
    for r in idm:
        x = r.x_m * 1e6
        xs.append(np.stack([x, diff._differentiate(x, dt)], axis=1))
        us.append(r.drive_v[:, None] / 100.0)
    fl = [lambda x, v: np.sign(v), lambda x, v: v * np.abs(v)]
    names = [lambda a, b: f"sign({b})", lambda a, b: f"{b}|{b}|"]
    hidden = None
    if oracle:
        kind, scale = ORACLE[case]
        if kind == "sign_v_sin_x":
            fl += [lambda x, v: np.sign(v) * np.sin(2 * np.pi * x / scale), lambda x, v: np.sign(v) * np.cos(2 * np.pi * x / scale)]
            names += [lambda a, b: f"sign({b}) sin(2 pi {a} / {scale:g} um)", lambda a, b: f"sign({b}) cos(2 pi {a} / {scale:g} um)"]
            hidden = "sign(v) sin"
        elif kind == "sin_x":
            fl += [lambda x, v: np.sin(2 * np.pi * x / scale), lambda x, v: np.cos(2 * np.pi * x / scale)]
            names += [lambda a, b: f"sin(2 pi {a} / {scale:g} um)", lambda a, b: f"cos(2 pi {a} / {scale:g} um)"]
            hidden = "sin(2 pi x"
    lib = ps.PolynomialLibrary(degree=2) + ps.CustomLibrary(library_functions=fl, function_names=names)
    if oracle and ORACLE[case][0] == "sin_t":
        # time is not a state: the oracle gets the vibration's sin/cos as extra inputs, per recording
        f = ORACLE[case][1] * 1e-3  # per ms
        us = [np.concatenate([u, np.sin(2 * np.pi * f * np.arange(len(u)) * dt)[:, None],
                              np.cos(2 * np.pi * f * np.arange(len(u)) * dt)[:, None]], axis=1) for u in us]
        hidden = ("s", "c")
    model = ps.SINDy(feature_library=lib, optimizer=ps.STLSQ(threshold=0.05), differentiation_method=diff)
    feat = ["x", "v", "u"] + (["s", "c"] if us[0].shape[1] == 3 else [])
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(xs[:-1], t=dt, u=us[:-1], feature_names=feat)
        score = float(model.score(xs[-1], t=dt, u=us[-1]))
    fit_s = time.perf_counter() - t0
    eq = model.equations(precision=3)[1]
    coefs = model.coefficients()[1]
    fnames = model.get_feature_names()
    n_terms = int(np.count_nonzero(coefs))
    def is_hidden(name: str) -> bool:
        return name in hidden if isinstance(hidden, tuple) else bool(hidden) and name.startswith(hidden)

    hid = [f"{c:.3g} {n}" for c, n in zip(coefs, fnames) if c != 0 and is_hidden(n)]
    # re-simulate x from rest by the learned equations (RK4 on the sample grid), first 20 ms
    x0, u0 = xs[0], us[0]
    n = min(400, len(x0))
    y = x0[0].copy()
    out = [y[0]]
    ok = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i in range(n - 1):
            u = u0[i:i + 1]
            f = lambda s: model.predict(s[None, :], u=u)[0]  # noqa: E731
            k1 = f(y)
            k2 = f(y + 0.5 * dt * k1)
            k3 = f(y + 0.5 * dt * k2)
            k4 = f(y + dt * k3)
            y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if not np.all(np.isfinite(y)) or abs(y[0]) > 1e6:
                ok = False
                break
            out.append(y[0])
    sim_rms = float(np.sqrt(np.mean((np.array(out) - x0[:len(out), 0]) ** 2))) * 1e3 if ok else float("inf")
    return {"equation_v": eq, "terms": n_terms, "hidden_terms": hid, "heldout_r2": score,
            "resim_rms_nm": sim_rms, "fit_s": fit_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--full", action="store_true", help="run the library's candidates first (slower)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for case in args.cases.split(","):
        recs = recordings(case)
        t0, c0 = time.perf_counter(), time.process_time()
        d = diagnose(recs) if args.full else diagnose(recs, library=())
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        j = d.as_json()
        disc = j.get("discovered") or {}
        row = {"case": case, "hidden": CASES[case][0], "verdict": j["verdict"], "floor_nm": j["noise_floor_m"] * 1e9,
               "rms_nominal_nm": j["rms_nominal_m"] * 1e9, "found": disc.get("found", False),
               "terms": [f"{t['equation']} [{t['library']}]" for t in disc.get("terms", [])],
               "rms_after_nm": disc.get("rms_after_m", j["rms_nominal_m"]) * 1e9, "cv_ratio": disc.get("cv_ratio"),
               "diagnose_s": wall, "diagnose_cpu_s": cpu,
               "sindy": sindy(recs, case, False), "sindy_oracle": sindy(recs, case, True)}
        rows.append(row)
        print(f"# {case} done in {wall:.0f} s", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=1, default=float))
        return 0
    print("| case | hidden | verdict | discovered | rms nominal -> with it (nm) | floor (nm) | held-out x | diagnose wall / CPU (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        terms = "; ".join(r["terms"]) or "-"
        cv = f"{r['cv_ratio']:.2f}" if r["cv_ratio"] is not None else "-"
        print(f"| {r['case']} | {r['hidden']} | {r['verdict']} | {terms} | {r['rms_nominal_nm']:.4g} -> "
              f"{r['rms_after_nm']:.3g} | {r['floor_nm']:.3g} | {cv} | {r['diagnose_s']:.0f} / {r['diagnose_cpu_s']:.0f} |")
    print(f"\n(CPU: this process; --full adds the candidates' fit workers. Load average at the end: {os.getloadavg()[0]:.1f})\n")
    print()
    print("| case | PySINDy library | terms in dv/dt | hidden basis found (um/ms^2) | truth | held-out R^2 of the derivatives | x re-simulated, first 20 ms (nm rms) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        for lib, s in (("generic", r["sindy"]), ("oracle", r["sindy_oracle"])):
            print(f"| {r['case']} | {lib} | {s['terms']} | {'; '.join(s['hidden_terms']) or '-'} | "
                  f"{TRUTH[r['case']] if lib == 'oracle' else '-'} | {s['heldout_r2']:.3f} | "
                  f"{s['resim_rms_nm']:.3g} |")
    print()
    for r in rows:
        print(f"- {r['case']}, PySINDy oracle dv/dt = {r['sindy_oracle']['equation_v']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
