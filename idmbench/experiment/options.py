"""Run options by name -> a validated :class:`~idmbench.experiment.bench.RunRequest`.

One code path for ``idmbench run`` / ``idmbench sim`` (click gives the options as a dict) and
for the Python API (:meth:`idmbench.Bench.run`, :func:`idmbench.sim` take the CLI's option
names as keywords). Defaults live here; the click options show the same values (a test checks).
"""

from __future__ import annotations

import datetime as _dt
import difflib
import os

from idmbench.errors import ConfigError, UnknownOption

RUN_DEFAULTS = {
    "wave": "sawtooth", "amp_v": 100.0, "freq_hz": 300.0, "duty": 0.95, "cycles": 40, "hold_s": 0.005,
    "table_file": None, "setup": None, "device_file": None, "out_file": None, "plot_file": None,
    "max_amp_v": 100.0, "max_freq_hz": 5000.0, "stage": None, "move": None, "lag": 0.0, "channels": (),
    "raw_phases": False, "camera_fps": None, "camera_out": None, "camera_dir": None, "drive_file": None,
}
"""Every run option by its internal key, with the CLI's default."""

API_NAMES = {
    "wave": "wave", "amp": "amp_v", "freq": "freq_hz", "duty": "duty", "cycles": "cycles", "hold": "hold_s",
    "table": "table_file", "setup": "setup", "device": "device_file", "out": "out_file", "plot": "plot_file",
    "max_amp": "max_amp_v", "max_freq": "max_freq_hz", "stage": "stage", "move": "move", "lag": "lag",
    "ch": "channels", "raw_phases": "raw_phases", "camera": "camera_fps", "camera_out": "camera_out",
    "camera_dir": "camera_dir", "drive": "drive_file",
}
"""Keyword of the Python API (the CLI option without its dashes) -> internal key."""

PLANAR_ONLY = (("move", None, "--move"), ("lag", 0.0, "--lag"), ("channels", (), "--ch"), ("raw_phases", False, "--raw-phases"))
"""Options that only a planar run takes: (keyword, default, option name)."""


def from_keywords(given: dict, allowed: tuple[str, ...], where: str) -> dict:
    """API keywords (``amp=``, ``freq=``, ``ch=`` ...) -> the internal option dict, defaults filled in.

    ``allowed``: the API names this call takes; anything else raises :class:`UnknownOption`
    (a ConfigError and a TypeError) naming it, with the closest allowed name.
    """
    for name in given:
        if name not in allowed:
            close = difflib.get_close_matches(name, allowed, n=1)
            hint = f" (did you mean {close[0]}=?)" if close else ""
            raise UnknownOption(f"{where}: unknown option {name}={given[name]!r}{hint}; it takes "
                                f"{', '.join(n + '=' for n in allowed)}")
    kw = dict(RUN_DEFAULTS)
    for name, value in given.items():
        key = API_NAMES[name]
        if key == "channels":
            value = (value,) if isinstance(value, str) else tuple(value or ())
        kw[key] = None if value is None and RUN_DEFAULTS[key] is None else value
    for key in ("table_file", "device_file", "out_file", "plot_file", "camera_out", "camera_dir", "drive_file"):
        if kw[key] is not None:
            kw[key] = os.fspath(kw[key])
    return kw


def run_stage(kw: dict) -> str:
    """The stage of the run: --stage, else the replayed recording's or the device profile's, else linear."""
    if kw["stage"]:
        return kw["stage"]
    if kw.get("drive_file"):
        from idmbench.recording import peek_stage

        return peek_stage(kw["drive_file"])
    if kw["device_file"]:
        from idmbench.experiment.bench import load_device_profile

        return "planar" if load_device_profile(kw["device_file"]).is_planar else "linear"
    return "linear"


def timestamp() -> str:
    """Local time to the millisecond, for default file names (``20261215-093000-123``)."""
    return _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]


def default_out_path(wave: str, command: str) -> str:
    """``runs/<time>-<command>-<wave>.csv``: where a run's recording goes when no ``out`` is given."""
    return os.path.join("runs", f"{timestamp()}-{command}-{wave}.csv")


def check_camera_options(kw: dict, port: str | None) -> None:
    """``run --camera``: refuse camera options on a linear run, or without what they need."""
    fps, out, folder = kw.get("camera_fps"), kw.get("camera_out"), kw.get("camera_dir")
    if (fps is not None or out or folder) and run_stage(kw) != "planar":
        raise ConfigError("--camera, --camera-out and --camera-dir are for the planar stage (--stage planar)")
    if fps is None and (out or folder):
        raise ConfigError("--camera-out and --camera-dir need --camera FPS")
    if fps is not None and port is not None and folder is None:
        raise ConfigError("--camera with --port needs --camera-dir (the folder where the camera leaves its frames)")


def request_from_options(kw: dict, command: str):
    """The validated RunRequest of a run's options (internal keys, see :data:`RUN_DEFAULTS`)."""
    from idmbench.experiment.bench import RunRequest, planar_spec_from_options

    stage = run_stage(kw)
    if stage == "planar":
        if kw["setup"] or kw["table_file"]:
            raise ConfigError("--setup and --table are for the linear bench; a planar channel takes --ch N:table,table=FILE")
        replay = bool(kw.get("drive_file")) and not (kw["move"] or kw["channels"])
        spec = None if replay else planar_spec_from_options(
            move=kw["move"], lag=kw["lag"], channels=kw["channels"], wave=kw["wave"], amp_v=kw["amp_v"],
            freq_hz=kw["freq_hz"], duty=kw["duty"], cycles=kw["cycles"], hold_s=kw["hold_s"], raw_phases=kw["raw_phases"])
        out = kw["out_file"] or default_out_path(kw["move"] or "planar", command)
        return RunRequest.for_planar(spec, device_file=kw["device_file"], out=out, plot=kw["plot_file"],
                                     max_amp_v=kw["max_amp_v"], max_freq_hz=kw["max_freq_hz"], move=kw["move"],
                                     camera_fps=kw.get("camera_fps"), camera_out=kw.get("camera_out"),
                                     camera_dir=kw.get("camera_dir"))
    given = [name for key, default, name in PLANAR_ONLY if kw[key] != default]
    if given:
        raise ConfigError(f"{', '.join(given)}: planar option(s) for a linear bench (add --stage planar with a planar device)")
    out = kw["out_file"] or default_out_path(kw["wave"], command)
    return RunRequest.from_options(
        wave=kw["wave"], amp_v=kw["amp_v"], freq_hz=kw["freq_hz"], duty=kw["duty"], cycles=kw["cycles"],
        hold_s=kw["hold_s"], table_file=kw["table_file"], setup=kw["setup"], device_file=kw["device_file"],
        out=out, plot=kw["plot_file"], max_amp_v=kw["max_amp_v"], max_freq_hz=kw["max_freq_hz"],
    )


DIRECTION_ALIASES = {"+x": 0.0, "x": 0.0, "+y": 90.0, "y": 90.0, "-x": 180.0, "-y": 270.0}


def parse_direction(text: str | float) -> float:
    """``+x``, ``-y``, ``45``, ``45deg`` (or a number) -> degrees CCW from +x in [0, 360); ConfigError otherwise."""
    if not isinstance(text, str):
        return float(text) % 360.0
    key = text.strip().lower()
    if key in DIRECTION_ALIASES:
        return DIRECTION_ALIASES[key]
    try:
        return float(key.removesuffix("deg")) % 360.0
    except ValueError:
        raise ConfigError(f"direction {text!r}: give degrees CCW from +x (e.g. 0, 45, 90) or +x, -x, +y, -y") from None
