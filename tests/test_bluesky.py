"""idmbench.bluesky against the emulator: a Bluesky scan of 11 closed-loop targets with the laser
as detector, end to end, and its documents."""

import pytest

pytest.importorskip("ophyd_async", reason="the [bluesky] extra is not installed (pip install '.[bluesky]')")
pytest.importorskip("bluesky", reason="the [bluesky] extra is not installed (pip install '.[bluesky]')")

import bluesky.plan_stubs as bps
import bluesky.plans as bp
from bluesky import RunEngine

import idmbench
from idmbench.experiment.goto import MoveFailed


def test_scan_of_11_targets_with_the_laser(tmp_path):
    from idmbench.bluesky import Laser, Slider

    docs = []
    RE = RunEngine({})
    RE.subscribe(lambda name, doc: docs.append((name, doc)))
    targets = [i * 2e-6 for i in range(11)]  # 0 .. 20 um
    with idmbench.Bench.open() as bench:
        slider = Slider(bench, name="slider", tolerance=5e-9, out_dir=tmp_path / "moves")
        laser = Laser(bench, name="laser")
        RE(bp.list_scan([laser], slider, targets))
    names = [n for n, _ in docs]
    assert names[0] == "start" and names[1] == "descriptor" and names[-1] == "stop"
    events = [d for n, d in docs if n == "event"]
    assert len(events) == 11 and docs[-1][1]["exit_status"] == "success" and docs[-1][1]["num_events"]["primary"] == 11
    desc = docs[1][1]
    keys = desc["data_keys"]
    rb = next(k for k in keys if k.startswith("slider") and "setpoint" not in k)
    assert keys[rb]["units"] == "m" and keys["laser-position"]["units"] == "m"
    for target, ev in zip(targets, events):
        # settled inside the 5 nm window (the readback is the laser averaged over the controller's window)
        assert ev["data"][rb] == pytest.approx(target, abs=6e-9)
        assert ev["data"]["laser-position"] == ev["data"][rb]
    recordings = sorted((tmp_path / "moves").glob("move-*.csv"))
    assert len(recordings) == 11 and (tmp_path / "moves" / "stepmap.csv").exists()  # measured once
    rec = idmbench.read_recording(recordings[-1])
    assert rec.meta["mode"] == "goto" and float(rec.meta["target_m"]) == pytest.approx(20e-6)


def test_a_failed_move_fails_the_status_and_the_plan(tmp_path):
    from idmbench.bluesky import Slider

    RE = RunEngine({})
    with idmbench.Bench.open() as bench:
        slider = Slider(bench, name="slider", timeout=0.01, out_dir=tmp_path)
        with pytest.raises(Exception) as exc:
            RE(bps.mv(slider, 50e-6))  # 50 um in 10 ms: the move times out
    chain, e = [], exc.value
    while e is not None:
        chain.append(e)
        e = e.__cause__ or e.__context__
    assert any(isinstance(e, MoveFailed) and "timeout" in str(e) for e in chain), chain
    assert slider.last_move is None and len(list(tmp_path.glob("move-001.csv"))) == 1  # the failed move's recording kept


def test_planar_scan_of_x_with_the_three_axis_laser(tmp_path):
    from idmbench.bluesky import PlanarLaser, PlanarStage

    docs = []
    RE = RunEngine({})
    RE.subscribe(lambda name, doc: docs.append((name, doc)))
    targets = [0.0, 5e-6, 10e-6, 15e-6, 20e-6]
    with idmbench.Bench.open(stage="planar") as bench:
        stage = PlanarStage(bench, name="stage", out_dir=tmp_path / "moves")
        laser = PlanarLaser(bench, name="laser")
        RE(bp.list_scan([laser], stage.x, targets))
    events = [d for n, d in docs if n == "event"]
    assert len(events) == 5 and docs[-1][1]["exit_status"] == "success"
    for target, ev in zip(targets, events):
        d = ev["data"]
        # settled in the 10 nm / 2 urad window, y and theta held at 0
        assert d["stage-x-readback"] == pytest.approx(target, abs=11e-9) and d["laser-x"] == d["stage-x-readback"]
        assert abs(d["laser-y"]) <= 11e-9 and abs(d["laser-theta"]) <= 2.1e-6
    assert (tmp_path / "moves" / "planar-steps.csv").exists() and len(list((tmp_path / "moves").glob("move-*.csv"))) == 5
