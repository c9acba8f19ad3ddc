"""Result objects of the Python API: the CLI's ``--json`` fields as attributes.

Every result keeps the JSON object the CLI prints for the same command (``as_dict()`` returns
it: plain dicts, lists, str, int, float, bool and None, non-finite floats as None) and the
library object it came from (``raw``). ``result.mean_step_m`` is ``result.as_dict()["mean_step_m"]``;
nested objects are :class:`Fields` (a dict whose keys are also attributes:
``result.per_cycle.mean.dx_m``). In Jupyter a result shows a one-line summary and a table.
"""

from __future__ import annotations

import html
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from idmbench.units import fmt_m


def plain(o: Any) -> Any:
    """A JSON-ready copy: tuples -> lists, numpy scalars -> Python, paths -> str, NaN/inf -> None."""
    if isinstance(o, bool) or o is None or isinstance(o, str):
        return o
    if isinstance(o, float):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, int):
        return int(o)
    if isinstance(o, dict):
        return {str(k): plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [plain(v) for v in o]
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    if hasattr(o, "item") and getattr(o, "ndim", 1) == 0:  # numpy scalar
        return plain(o.item())
    if hasattr(o, "tolist"):
        return plain(o.tolist())
    return o


class Fields(dict):
    """A JSON object whose keys are also attributes (``f.dx_m`` is ``f["dx_m"]``)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return _wrap(self[name])
        except KeyError:
            raise AttributeError(f"no field {name!r} (fields: {', '.join(self)})") from None

    def __getitem__(self, key: str) -> Any:
        return _wrap(dict.__getitem__(self, key))

    def __dir__(self):
        return list(self)


def _wrap(v: Any) -> Any:
    if isinstance(v, dict) and not isinstance(v, Fields):
        return Fields(v)
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return [Fields(x) for x in v]
    return v


def _unwrap(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _unwrap(x) for k, x in dict.items(v)}
    if isinstance(v, list):
        return [_unwrap(x) for x in v]
    return v


class PlotImage:
    """A rendered plot (PNG bytes): Jupyter shows it; ``save(path)`` writes it."""

    def __init__(self, png: bytes):
        self.png = png

    def _repr_png_(self) -> bytes:
        return self.png

    def save(self, path: str | os.PathLike) -> Path:
        p = Path(path)
        p.write_bytes(self.png)
        return p

    def __repr__(self) -> str:
        return f"<PlotImage {len(self.png)} bytes PNG>"


def render(write) -> PlotImage:
    """Run ``write(path)`` (one of the CLI's plot writers) into a temporary PNG and keep its bytes."""
    with tempfile.TemporaryDirectory(prefix="idmbench-plot-") as tmp:
        path = Path(tmp) / "plot.png"
        write(path)
        return PlotImage(path.read_bytes())


class Result:
    """Base of the API's results: ``as_dict()`` (the CLI JSON), fields as attributes, ``raw``."""

    def __init__(self, data: dict, raw: Any = None):
        self._data = plain(data)
        self.raw = raw
        """The library object behind the result (for what the JSON leaves out)."""

    def as_dict(self) -> dict:
        """The CLI's ``--json`` object of the same command (a fresh copy)."""
        return _unwrap(self._data)

    def __getattr__(self, name: str) -> Any:
        data = self.__dict__.get("_data")
        if data is not None and name in data:
            return _wrap(data[name])
        raise AttributeError(f"{type(self).__name__} has no attribute or field {name!r}")

    def __getitem__(self, key: str) -> Any:
        return _wrap(self._data[key])

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self._data))

    def summary(self) -> str:
        """One line saying what the result is."""
        return ""

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.summary()}>"

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td style='text-align:left'>"
                       f"{html.escape(_short(v))}</td></tr>" for k, v in self._data.items())
        return (f"<div><b>{html.escape(type(self).__name__)}</b>: {html.escape(self.summary())}"
                f"<table>{rows}</table></div>")


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (dict, list)):
        text = repr(v)
        return text if len(text) <= 120 else text[:117] + "..."
    return str(v)


class RunResult(Result):
    """A run (``Bench.run``) or its simulation (``idmbench.sim``): ``idmbench run --json``'s fields.

    Linear bench: ``samples``, ``duration_s`` (s), ``net_travel_m``, ``mean_step_m`` (net travel /
    cycles), ``first_step_m``, ``step_pattern_m``, ``step_std_m`` (m), ``cycles``. Planar stage:
    ``net`` (``x_m``, ``y_m``, ``theta_rad``, ``theta_deg``), ``per_cycle`` (``mean``/``std`` of
    ``dx_m``, ``dy_m``, ``dtheta_rad``, ``dtheta_deg``; ``step_m``), ``first_cycle``, ``pattern``,
    ``direction_deg`` (deg CCW from +x). Both: ``faults``, ``out`` (the recording), ``plot``,
    ``complete``, ``device``, ``link`` (and ``camera`` with ``--camera``).
    """

    @property
    def planar(self) -> bool:
        return self._data.get("stage") == "planar"

    @property
    def recording(self):
        """The run's recording read back from ``out`` (a Recording or PlanarRecording)."""
        from idmbench.recording import read_recording

        if not self._data.get("out"):
            raise AttributeError("this run wrote no recording")
        return read_recording(self._data["out"], stage=None)

    def summary(self) -> str:
        d = self._data
        state = "complete" if d.get("complete", True) else "INCOMPLETE"
        if self.planar:
            m = d["per_cycle"]["mean"]
            head = "-" if d.get("direction_deg") is None else f"{d['direction_deg']:.2f} deg"
            dth = m["dtheta_deg"]
            return (f"planar, {d['cycles']} cycles: per cycle dx {fmt_m(m['dx_m'])}, dy {fmt_m(m['dy_m'])}, "
                    f"dtheta {dth * 1e3 if dth is not None else float('nan'):.4g} mdeg, heading {head}; {state}")
        return (f"{d['cycles']} cycles: mean step {fmt_m(d['mean_step_m'])}, net travel {fmt_m(d['net_travel_m'])}; "
                f"{state}")

    def plot(self, path: str | os.PathLike | None = None):
        """The time-position graph of the recording (planar: x-y path and rotation).

        ``path`` (.png/.svg/.pdf): write it there and return the path; None: a :class:`PlotImage`
        (shown inline in Jupyter)."""
        from idmbench.experiment.bench import plot_run

        if not self._data.get("out"):
            raise AttributeError("this run wrote no recording to plot")
        if path is not None:
            from idmbench.plotting import check_plot_path

            return plot_run(Path(self._data["out"]), check_plot_path(path))
        return render(lambda p: plot_run(Path(self._data["out"]), p))


class GotoResult(Result):
    """Closed-loop moves (``Bench.goto``): ``idmbench goto --json``'s fields.

    One target: ``target_m``, ``status`` (settled | holding | in_window | moving | failed),
    ``reason``, ``final_error_m``, ``settle_time_s`` (s), ``steps``, ``overshoot_m``,
    ``max_error_while_holding_m``, ``samples``, ``out``, ``complete``. Several: ``moves`` (a list
    of those), ``settled`` (how many), ``max_abs_final_error_m``.
    """

    def summary(self) -> str:
        d = self._data
        if "moves" in d:
            return (f"{len(d['moves'])} moves, {d['settled']} settled, largest final error "
                    f"{fmt_m(d['max_abs_final_error_m'])}")
        t = "-" if d.get("settle_time_s") is None else f"{d['settle_time_s'] * 1e3:.1f} ms"
        return (f"to {fmt_m(d['target_m'])}: {d['status']}{' (' + d['reason'] + ')' if d.get('reason') else ''}, "
                f"final error {fmt_m(d['final_error_m'])}, settled in {t}, {d['steps']} steps")

    @property
    def moves(self) -> list:
        """Every move (one Fields each), also for a single target."""
        return [Fields(m) for m in self._data["moves"]] if "moves" in self._data else [Fields(self._data)]


class PlanarGotoResult(Result):
    """A closed-loop move of the planar stage (``Bench.goto_planar``): ``idmbench goto --stage planar
    --json``'s fields: ``target`` (x_m, y_m, theta_rad), ``status``, ``reason``, ``final_error_m``
    (distance in x, y), ``final_error_x_m``, ``final_error_y_m``, ``final_error_rad``,
    ``settle_time_s``, ``steps``, ``max_error_while_holding_m`` / ``_rad``, ``samples``, ``out``."""

    def summary(self) -> str:
        d = self._data
        t = d["target"]
        err = "-" if d.get("final_error_m") is None else f"{fmt_m(d['final_error_m'])}, {d['final_error_rad'] * 1e6:.3f} urad"
        return (f"to ({fmt_m(t['x_m'])}, {fmt_m(t['y_m'])}, {t['theta_rad'] * 1e6:.2f} urad): {d['status']}"
                f"{' (' + d['reason'] + ')' if d.get('reason') else ''}, final error {err}, {d['steps']} steps")


class CalibrationResult(Result):
    """``idmbench calibrate steps --json``'s fields: ``out`` (the map CSV), ``freq_hz``, ``points``,
    ``largest_forward_m``, ``largest_backward_m``, ``source``, ``shaper_half_ticks`` (the shaped
    steps' ZVD spacing, 0: plain steps only), ``ringing_hz`` (what the probe saw, or None);
    ``raw`` is the StepMap."""

    def summary(self) -> str:
        d = self._data
        if d.get("stage") == "planar":
            return f"planar step table: {d['amplitudes']} amplitudes at {d['freq_hz']:g} Hz -> {d['out']}"
        return (f"{d['points']} amplitudes at {d['freq_hz']:g} Hz: steps up to {fmt_m(d['largest_forward_m'])} "
                f"forward, {fmt_m(d['largest_backward_m'])} backward")


class IdentifyResult(Result):
    """``idmbench identify --json``'s fields: ``params`` (k N/m, c N s/m, d m/V, mu), ``stderr``,
    ``ci95``, ``fit_rms_m``, ``noise_floor_m``, ``modes``, ``thesis``, ``recordings``, ``warnings``,
    ``saved``, ``model_file``."""

    def summary(self) -> str:
        units = {"k": "N/m", "c": "N s/m", "d": "m/V", "mu": ""}
        ps = ", ".join(f"{k} = {v:.5g} {units.get(k, '')}".rstrip() for k, v in self._data["params"].items())
        return f"{ps}; fit rms {fmt_m(self._data['fit_rms_m'])}"

    def report(self) -> str:
        """A short text report: each parameter with its standard error and 95 % interval."""
        d = self._data
        lines = []
        for k, v in d["params"].items():
            se = d["stderr"][k]
            lo, hi = d["ci95"][k]
            lines.append(f"{k:>3} = {v:.6g} +- {se:.3g}  (95% CI {lo:.6g} .. {hi:.6g})")
        for k, v in d["fixed"].items():
            lines.append(f"{k:>3} = {v:.6g} (fixed, from the model)")
        lines.append(f"fit rms {fmt_m(d['fit_rms_m'])}, noise floor {fmt_m(d['noise_floor_m'])}")
        lines += [f"warning: {w}" for w in d["warnings"]]
        return "\n".join(lines)


class DiagnoseResult(Result):
    """``idmbench diagnose --json``'s fields: ``verdict`` (no_discrepancy | explained | unexplained),
    ``noise_floor_m``, ``rms_nominal_m``, ``rms_final_m``, ``nominal_fit``, ``effects`` (the
    selected missing physics), ``locations``, ``patterns``, ``recordings``, ``candidates``, ``warnings``
    (``report`` when one was written)."""

    def summary(self) -> str:
        d = self._data
        eff = ", ".join(e["name"] for e in d["effects"]) or "none"
        return (f"{d['verdict']}: rms {fmt_m(d['rms_nominal_m'])} -> {fmt_m(d['rms_final_m'])} "
                f"(noise floor {fmt_m(d['noise_floor_m'])}); effects: {eff}")

    def report(self, folder: str | os.PathLike) -> Path:
        """Write the Markdown report with its plots into ``folder`` (as ``diagnose --report``); its path."""
        from idmbench.diagnose.report import write_report

        return write_report(self.raw, folder)


class TrackResult(Result):
    """``idmbench track --json``'s fields: ``frames``, ``ok_frames``, ``pixel_size_m``, ``failed``,
    ``total`` (dx_m, dy_m, dtheta_deg and their standard errors, last good frame vs the first),
    ``per_step`` (per drive cycle, when known), ``precision``, ``laser`` (with a laser recording).
    ``poses``: one row per frame."""

    def __init__(self, data: dict, raw: Any = None, poses: list | None = None):
        super().__init__(data, raw)
        self.poses = poses or []
        """Per frame: frame, t_s, x_m, y_m, theta_deg, their standard errors, ok, reason."""
        self.laser_poses = None
        """With ``track(laser=...)``: the laser's pose over each frame's exposure, (frames, 3), rel. frame 0."""

    def summary(self) -> str:
        d = self._data
        if "total" not in d:
            return f"{d['frames']} frames, {d['ok_frames']} ok"
        t = d["total"]
        return (f"{d['frames']} frames ({d['ok_frames']} ok): dx {fmt_m(t['dx_m'])}, dy {fmt_m(t['dy_m'])}, "
                f"dtheta {t['dtheta_deg'] * 1e3:.4g} mdeg")

    def plot(self, path: str | os.PathLike | None = None):
        """x, y (um) and theta (mdeg) per frame; ``path``: write there, else a :class:`PlotImage`."""
        from idmbench.camera.poses import plot_poses

        if path is not None:
            return plot_poses(self.poses, path, laser=self.laser_poses)
        return render(lambda p: plot_poses(self.poses, p, laser=self.laser_poses))


class BalanceResult(Result):
    """``idmbench balance --json``'s fields: ``direction_deg``, ``amps_v`` (signed: + forward,
    - backward, 0 off), ``senses``, ``per_cycle`` (along_m, across_m, dtheta_deg, heading_deg ...),
    ``start_amps_v``, ``start_per_cycle``, ``evaluations``, ``verified`` (the verifying run), ``on``."""

    def summary(self) -> str:
        d = self._data
        m = d["per_cycle"]
        return (f"{d['direction_deg']:g} deg on the {d['on']}: amps {', '.join(f'{a:+.2f}' for a in d['amps_v'])} V, "
                f"along {fmt_m(m['along_m'])}, across {fmt_m(m['across_m'])} per cycle")

    @property
    def verified_run(self) -> RunResult:
        """The verifying run as a RunResult."""
        return RunResult(self.as_dict()["verified"])
