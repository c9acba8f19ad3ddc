"""The public Python API (docs/api.md): each command's ``--json`` equals the API result's
``as_dict()``; keywords are the CLI's; the bench is left at 0 V with the emulator stopped on any exit;
a fresh interpreter that imports only ``idmbench`` drives the emulator."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import idmbench
from idmbench.errors import ConfigError, Interrupted, UnknownOption

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cli_json(capsys, *args) -> dict:
    """Run the CLI in this process (``--json``), return its JSON object."""
    from idmbench.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args] + ["--json"])
    cap = capsys.readouterr()
    assert exc.value.code == 0, cap.err
    return json.loads(cap.out)


def same_run(cli: dict, api) -> None:
    """The CLI's JSON equals the API's, but for the link's counters (a loaded machine retransmits)."""
    a = api.as_dict()
    assert set(cli["link"]) == set(a["link"]) and cli["link"]["url"] == a["link"]["url"]
    assert {**cli, "link": None} == {**a, "link": None}


# ------------------------------------------------------------------------------ run, sim: CLI == API


def test_run_on_the_emulator_cli_json_equals_api(tmp_path, capsys, emulator):
    url = emulator("--serial", "pty").url  # one device for both, one connection at a time (the port is locked)
    with idmbench.Bench.open(url) as bench:
        assert not bench.emulated and bench.stage == "linear"
        api = bench.run(wave="sawtooth", amp=80, freq=500, cycles=6, hold=0.002, out=tmp_path / "a.csv")
    cli = cli_json(capsys, "run", "--port", url, "--amp", 80, "--freq", 500, "--cycles", 6, "--hold", 0.002,
                   "--out", tmp_path / "a.csv")
    same_run(cli, api)
    assert api.mean_step_m == cli["mean_step_m"] and api.step_pattern_m == cli["step_pattern_m"]
    assert api.complete and api.out == str(tmp_path / "a.csv") and api.mean_step_m > 1e-7
    rec = api.recording
    assert len(rec) == api.samples and rec.x_m[-1] - rec.x_m[0] == pytest.approx(api.net_travel_m)
    assert "mean step" in repr(api) and "<table>" in api._repr_html_()


def test_planar_run_with_the_camera_cli_json_equals_api(tmp_path, capsys, emulator):
    frames = tmp_path / "frames"
    url = emulator("--serial", "pty", "--stage", "planar", "--camera-dir", frames).url
    with idmbench.Bench.open(url, camera_dir=frames) as bench:
        assert bench.stage == "planar"
        api = bench.run(move="+y", cycles=3, camera=200, out=tmp_path / "p.csv")
    cli = cli_json(capsys, "run", "--port", url, "--stage", "planar", "--move", "+y", "--cycles", 3, "--camera", 200,
                   "--camera-dir", frames, "--out", tmp_path / "p.csv")
    same_run(cli, api)
    assert api.planar and api.per_cycle.mean.dy_m == cli["per_cycle"]["mean"]["dy_m"] > 1e-8
    assert 60 < api.direction_deg < 120
    assert api.recording.pose.shape == (api.samples, 3)
    assert api.camera.frames == 3 and api.camera.out == str(tmp_path / "p.tif")
    # the frames tracked against the laser beside them: track --laser
    cli = cli_json(capsys, "track", tmp_path / "p.tif", "--laser", tmp_path / "p.csv")
    tracked = idmbench.track(tmp_path / "p.tif", laser=tmp_path / "p.csv")
    assert cli == tracked.as_dict() and tracked.laser.frames == 2 and tracked.laser.worst_in_se < 5
    assert tracked.laser_poses.shape == (3, 3)


@pytest.mark.parametrize("args, kw", [
    (["--cycles", 8, "--amp", 90, "--duty", 0.05], dict(cycles=8, amp=90, duty=0.05)),
    (["--stage", "planar", "--move", "cw", "--lag", 0.25, "--cycles", 4], dict(stage="planar", move="cw", lag=0.25, cycles=4)),
    (["--stage", "planar", "--ch", "1:sawtooth,amp=70", "--ch", "3:sawtooth,duty=0.05", "--cycles", 4],
     dict(stage="planar", ch=["1:sawtooth,amp=70", "3:sawtooth,duty=0.05"], cycles=4)),
])
def test_sim_cli_json_equals_api(tmp_path, capsys, args, kw):
    out = tmp_path / "s.csv"
    cli = cli_json(capsys, "sim", *args, "--out", out)
    api = idmbench.sim(out=out, **kw)
    assert cli == api.as_dict()
    assert api.samples > 0 and len(api.recording) == api.samples


def test_replay_and_plot(tmp_path):
    first = idmbench.sim(cycles=5, out=tmp_path / "a.csv")
    again = idmbench.sim(drive=first.out, out=tmp_path / "b.csv")
    assert again.mean_step_m == pytest.approx(first.mean_step_m, rel=1e-6)
    img = first.plot()
    assert img.png[:8] == b"\x89PNG\r\n\x1a\n" and img._repr_png_() == img.png
    assert first.plot(tmp_path / "a.svg").stat().st_size > 1000


# ------------------------------------------------------------------------------ keywords, errors


def test_unknown_and_bad_keywords_are_refused_before_anything_moves(tmp_path):
    with pytest.raises(UnknownOption, match=r"amp_v=3.*did you mean amp="):
        idmbench.sim(amp_v=3)
    with pytest.raises(TypeError, match="device="):  # a ConfigError and a TypeError
        idmbench.sim(devcie="x.toml")
    with pytest.raises(ConfigError, match="planar option"):
        idmbench.sim(move="+y")
    with pytest.raises(ConfigError, match="host safety limit"):
        idmbench.sim(amp=100, max_amp=50)
    with pytest.raises(ConfigError, match="--amp|amplitude"):
        idmbench.sim(amp=120)
    assert not list(tmp_path.iterdir())
    assert UnknownOption.retryable is False and idmbench.LinkTimeout.retryable and not idmbench.DeviceGone.retryable


def test_cli_defaults_are_the_api_defaults():
    from idmbench.cli.bench_cmds import run, sim
    from idmbench.experiment.options import API_NAMES, RUN_DEFAULTS

    by_key = {v: k for k, v in API_NAMES.items()}
    for cmd in (run, sim):
        for p in cmd.params:
            if p.name in RUN_DEFAULTS:
                default = p.default
                if p.multiple or p.is_flag:  # click >= 8.2 marks "no default" with a sentinel
                    default = tuple(default) if isinstance(default, (list, tuple)) else bool(default) if p.is_flag else ()
                assert default == RUN_DEFAULTS[p.name] or (default is None and RUN_DEFAULTS[p.name] is None), p.name
                assert p.name in by_key
    assert set(by_key) >= {"amp_v", "freq_hz", "hold_s", "channels", "out_file"}


def test_exit_stops_the_emulator_on_exceptions_and_ctrl_c(tmp_path):
    with pytest.raises(KeyboardInterrupt):  # Ctrl-C in the user's block, between runs
        with idmbench.Bench.open() as bench:
            proc = bench.raw.emulator.proc
            raise KeyboardInterrupt
    assert proc.poll() is not None

    def interrupt(done, total, what):
        raise KeyboardInterrupt

    from idmbench.protocol import DeviceState

    with idmbench.Bench.open() as bench:
        proc = bench.raw.emulator.proc
        with pytest.raises(Interrupted, match="0 V"):  # Ctrl-C during a run
            bench.run(cycles=400, out=tmp_path / "i.csv", progress=interrupt)
        st = bench.raw.client.status()
        assert st.state != DeviceState.RUNNING and st.tick < 400 * 20000 / 300  # stopped early, drive at 0 V
    assert proc.poll() is not None
    kept = tmp_path / "i.csv.partial"
    assert kept.exists() and "# complete: false" in kept.read_text()
    with pytest.raises(ConfigError, match="closed"):
        bench.run(cycles=2)


# ------------------------------------------------------------------------------ recordings


def test_read_recording_and_to_pandas(tmp_path, monkeypatch):
    r = idmbench.sim(cycles=4, out=tmp_path / "a.csv")
    rec = idmbench.read_recording(r.out)
    assert rec.stage == "linear" and np.allclose(rec.x_m[-1] - rec.x_m[0], r.net_travel_m)
    monkeypatch.setitem(sys.modules, "pandas", None)  # as if not installed
    with pytest.raises(idmbench.RecordingError, match="pip install pandas"):
        rec.to_pandas()
    monkeypatch.delitem(sys.modules, "pandas")
    pd = pytest.importorskip("pandas", reason="pandas not installed (optional)")
    df = rec.to_pandas()
    assert list(df.columns[:3]) == ["t_s", "drive_v", "x_m"] and "word" in df and len(df) == len(rec)
    assert df.attrs["meta"]["cycles"] == "4"
    p = idmbench.sim(stage="planar", move="30", cycles=3, out=tmp_path / "p.csv")
    dfp = idmbench.read_recording(p.out).to_pandas()
    assert isinstance(dfp, pd.DataFrame) and {"x_m", "y_m", "theta_rad", "drive3_v"} <= set(dfp.columns)


# ------------------------------------------------------------------------------ identify, diagnose, track, balance


@pytest.fixture(scope="module")
def idm_folder(tmp_path_factory):
    """Two short IDM recordings of the nominal bench's model (mu only is identifiable)."""
    folder = tmp_path_factory.mktemp("idm")
    for name, duty in (("fwd", 0.95), ("bwd", 0.05)):
        idmbench.sim(cycles=12, duty=duty, hold=0.01, out=folder / f"{name}.csv")
    return folder


def test_identify_cli_json_equals_api(idm_folder, capsys, tmp_path):
    cli = cli_json(capsys, "identify", idm_folder, "--out", tmp_path / "m.toml")
    api = idmbench.identify(idm_folder, out=tmp_path / "m.toml")
    assert cli == api.as_dict()
    assert set(api.params) == {"mu"} and api.params.mu == pytest.approx(cli["params"]["mu"])
    recs = [idmbench.read_recording(p) for p in sorted(idm_folder.glob("*.csv"))]
    assert idmbench.identify(recs).params == api.params  # Recording objects work too
    assert "mu =" in api.report() and "mu" in repr(api)


def test_diagnose_cli_json_equals_api(idm_folder, capsys):
    cli = cli_json(capsys, "diagnose", idm_folder)
    seen = []
    api = idmbench.diagnose(idm_folder, progress=lambda done, total, what: seen.append((done, total, what)))
    assert cli == api.as_dict()
    assert api.verdict in ("no_discrepancy", "explained", "unexplained") and seen and seen[0][2] == "nominal refit"


def test_track_cli_json_equals_api(tmp_path, capsys):
    from tests.test_camera import PX, _stack

    path, frames = _stack(tmp_path, n=3, shift_px=0.5)
    cli = cli_json(capsys, "track", path)
    api = idmbench.track(path)
    assert cli == api.as_dict()
    assert api.total.dx_m == pytest.approx(frames[-1].true_pose[0] - frames[0].true_pose[0], abs=0.02 * PX)
    arrays = idmbench.track([f.image for f in frames], pixel_size_um=api.pixel_size_m * 1e6)
    assert arrays.total.dx_m == pytest.approx(api.total.dx_m)
    assert len(api.poses) == 3 and api.plot()._repr_png_()[:4] == b"\x89PNG"


def test_balance_cli_json_equals_api(tmp_path, capsys):
    cli = cli_json(capsys, "balance", "90", "--model", "--cycles", 6, "--verify-cycles", 6, "--out", tmp_path / "v.csv")
    api = idmbench.balance("+y", cycles=6, verify_cycles=6, out=tmp_path / "v.csv")
    assert cli == api.as_dict()
    assert api.on == "model" and abs(api.per_cycle.across_m) < abs(api.per_cycle.along_m)
    assert api.verified_run.planar


# ------------------------------------------------------------------------------ a fresh interpreter


def test_fresh_interpreter_importing_only_idmbench(tmp_path):
    """``python -I`` (no user site, no PYTHONPATH, no cwd on the path) with the repo as the only
    addition: import idmbench (nothing heavy loads), then a short run on the emulator and the model."""
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {ROOT!r})
        import idmbench
        heavy = [m for m in ("numpy", "numba", "scipy", "matplotlib", "rich", "click") if m in sys.modules]
        assert not heavy, heavy
        with idmbench.Bench.open() as bench:
            r = bench.run(cycles=5, amp=90, out="run.csv")
        s = idmbench.sim(cycles=5, amp=90, out="sim.csv")
        rec = idmbench.read_recording("run.csv")
        print(r.mean_step_m, s.mean_step_m, len(rec), r.complete)
    """)
    env = {"PATH": os.environ.get("PATH", ""), "HOME": os.environ.get("HOME", "/tmp"), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-I", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    run_step, sim_step, n, complete = p.stdout.split()
    assert float(run_step) == pytest.approx(float(sim_step), rel=1e-9) and complete == "True" and int(n) > 0


# ------------------------------------------------------------------------------ closed loop


def test_calibrate_and_goto_cli_json_equals_api(tmp_path, capsys, emulator):
    """Moves start where the slider is: each side runs calibrate then goto on a fresh emulator."""
    a, b = emulator("--serial", "pty").url, emulator("--serial", "pty").url
    smap = tmp_path / "map.csv"
    cli_cal = cli_json(capsys, "calibrate", "steps", "--port", a, "--out", smap)
    cli = cli_json(capsys, "goto", "--port", a, "12um", "3.5um", "--map", smap, "--tol", "5nm", "--out", tmp_path / "g.csv")
    with idmbench.Bench.open(b) as bench:
        cal = bench.calibrate_steps(out=smap)
        api = bench.goto(12e-6, "3.5um", map=smap, tol=5e-9, out=tmp_path / "g.csv")
        assert bench.last_position_m == pytest.approx(3.5e-6, abs=5e-9)
    assert cli_cal == cal.as_dict() and cal.points > 10
    assert cli == api.as_dict()
    assert api.settled == 2 and [m.status for m in api.moves] == ["settled", "settled"]
    assert abs(api.moves[0].final_error_m) <= 5e-9 and "2 moves" in repr(api)


def test_planar_calibrate_and_goto_cli_json_equals_api(tmp_path, capsys, emulator):
    a, b = (emulator("--serial", "pty", "--stage", "planar").url for _ in range(2))
    table = tmp_path / "planar-steps.csv"
    cli_cal = cli_json(capsys, "calibrate", "steps", "--stage", "planar", "--port", a, "--out", table)
    cli = cli_json(capsys, "goto", "--stage", "planar", "--port", a, "8um", "-3um", "40urad", "--map", table,
                   "--out", tmp_path / "g.csv")
    with idmbench.Bench.open(b) as bench:
        cal = bench.calibrate_planar_steps(out=table)
        api = bench.goto_planar("8um", -3e-6, "40urad", map=table, out=tmp_path / "g.csv")
    assert cli_cal["amplitudes"] == cal.amplitudes and cli_cal["out"] == cal.out
    assert cli == api.as_dict() and api.status == "settled" and api.final_error_m <= 10e-9
    assert bench.last_pose[0] == pytest.approx(8e-6, abs=10e-9) and "settled" in repr(api)


def test_progress_in_a_terminal_and_in_jupyter(monkeypatch, capsys):
    from idmbench.api import progress as prog

    with prog.Progress(True, "running") as p:  # a terminal: one line rewritten in place
        p.update(50, 100)
        p.update(100, 100)
    err = capsys.readouterr().err
    assert "\r" in err and "100.0%" in err and err.endswith("\n")
    with prog.Progress(None, "running") as p:  # the default outside Jupyter: quiet
        assert p.ticks() is None
        p.update(1, 2)
    assert capsys.readouterr().err == ""
    pytest.importorskip("IPython")
    shown = []

    class Handle:
        def update(self, obj):
            shown.append(obj.data)

    def display(obj, display_id=False):
        shown.append(obj.data)
        return Handle()

    monkeypatch.setattr(prog, "in_jupyter", lambda: True)
    monkeypatch.setattr("IPython.display.display", display)
    with prog.Progress(None, "tracking") as p:  # in Jupyter: an HTML bar updated in place
        p.update(0, 4)
        p.update(4, 4)
    assert len(shown) == 2 and "<progress value='1.000'" in shown[-1] and "tracking 4/4" in shown[-1]


def test_a_device_fault_raises_bench_fault_with_the_partial_run(tmp_path):
    with idmbench.Bench.open(device=os.path.join(ROOT, "configs", "devices", "beam-block.toml")) as bench:
        with pytest.raises(idmbench.BenchFault) as exc:
            bench.run(cycles=400, out=tmp_path / "f.csv")
    r = exc.value.result
    assert isinstance(r, idmbench.RunResult) and not r.complete and r.faults[0]["code"] == "laser_invalid"
    assert r.out.endswith(".partial") and idmbench.read_recording(r.out).meta["complete"] == "false"
    assert exc.value.retryable is False
