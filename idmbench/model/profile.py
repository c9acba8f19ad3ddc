"""Device profiles: TOML description of one (emulated) bench.

Tables (every table and key optional; what is left out takes the nominal default):

``[plant]``   the :class:`~idmbench.model.params.PlantParams` fields (SI units)
``[sensor]``  ``optics_n`` (64/128/256), ``noise_m`` (rms position noise before quantisation, m),
              ``seed`` (noise generator seed)
``[device]``  ``name``, ``buffer_capacity`` (samples), ``max_amp_v``, ``max_freq_hz``, ``travel_m``
              (closed-loop targets are refused beyond +-travel_m from the laser's zero)
``[effects.NAME]`` one table per effect of :mod:`idmbench.model.effects` with its parameters,
              e.g. ``[effects.tilt] angle_deg = 0.5`` (what the nominal model leaves out)
``[stage]``   ``kind``: ``"linear"`` (the 1-D bench, default) or ``"planar"`` (the 2-D three-actuator
              stage of thesis Ch. 3)
``[planar]``  planar stage only: the :class:`~idmbench.model.planar_params.PlanarParams` fields
              (plate M, I, R, mu, g, amp_cutoff_hz, friction, moment_factor; per-actuator m, k,
              c, r, phi_deg, d as a number for all three or a list of three)
``[planar_laser]`` planar stage only: ``baseline_m`` (distance of the two y beams), ``mirror_offset_m``
``[camera]``  planar stage only: the emulated camera looking at the plate
              (:class:`~idmbench.model.camera.CameraConfig`; docs/camera.md)
``[faults]``  ``beam_block_at_s`` (laser word invalid from that time on), ``crash_at_s`` (the
              emulator process dies), ``stall_at_s`` (it stops answering), times in s of bench
              time; ``beam_block_axis`` (planar: which axis is blocked, ``x``, ``y1`` or ``y2``);
              ``corrupt_rate`` / ``drop_rate`` (fraction of link bytes flipped / dropped,
              both ways), ``link_seed``

Parsing is strict: an unknown table or key, or a value of the wrong type, is refused with a
message that names it (``[plant] k: must be > 0``), before anything runs.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from idmbench.model.constants import DEFAULT_OPTICS_N, OPTICS_N, V_MAX
from idmbench.model.drive import MAX_FREQ_HZ
from idmbench.model.effects import EffectSet, effects_from_dict
from idmbench.model.params import PlantParams
from idmbench.model.planar_params import PlanarParams
from idmbench.model.planar_sensor import AXES, LaserGeometry

if TYPE_CHECKING:  # pragma: no cover
    from idmbench.model.camera import CameraConfig

STAGE_KINDS = ("linear", "planar")


class ProfileError(ValueError):
    """A device profile that cannot be used; the message names the table and key."""


@dataclass(frozen=True)
class SensorConfig:
    """Interferometer: optics factor N, rms noise before quantisation (m), noise seed.

    The default is the nominal bench: plane-mirror optics and 2 nm rms noise, seed 1.
    """

    optics_n: int = DEFAULT_OPTICS_N
    noise_m: float = 2e-9
    seed: int = 1


@dataclass(frozen=True)
class DeviceConfig:
    """Device identity and limits: buffer in samples, maximum voltage (V) and frequency (Hz),
    travel of the slider either side of the laser's zero (m, for closed-loop targets)."""

    name: str = "firmware_sim"
    buffer_capacity: int = 16384
    max_amp_v: float = V_MAX
    max_freq_hz: float = MAX_FREQ_HZ
    travel_m: float = 0.01


@dataclass(frozen=True)
class FaultConfig:
    """Injected faults for tests and demonstrations (times in s of bench time; None = never).

    ``corrupt_rate`` and ``drop_rate`` are per byte on the link, both directions, drawn from a
    generator seeded with ``link_seed`` (deterministic).
    """

    beam_block_at_s: float | None = None
    beam_block_axis: str = "x"
    crash_at_s: float | None = None
    stall_at_s: float | None = None
    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    link_seed: int = 0

    @property
    def link_faulty(self) -> bool:
        return self.corrupt_rate > 0 or self.drop_rate > 0


@dataclass(frozen=True)
class StageConfig:
    """Which bench the profile describes: ``linear`` (1-D) or ``planar`` (x, y, theta)."""

    kind: str = "linear"


@dataclass(frozen=True)
class DeviceProfile:
    """One bench: a linear profile uses ``plant``; a planar one ``planar`` and ``planar_laser``."""

    stage: StageConfig = field(default_factory=StageConfig)
    planar: PlanarParams = field(default_factory=PlanarParams)
    planar_laser: LaserGeometry = field(default_factory=LaserGeometry)
    camera: "CameraConfig | None" = None
    """The ``[camera]`` table (None: no table; a camera run then uses the defaults)."""
    plant: PlantParams = field(default_factory=PlantParams)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    effects: EffectSet = field(default_factory=EffectSet)
    source: str = "<default>"

    @property
    def is_planar(self) -> bool:
        return self.stage.kind == "planar"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_table(table_name: str, raw: Any, cls: type) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ProfileError(f"[{table_name}] must be a table")
    known = {f.name: f for f in fields(cls)}
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in known:
            raise ProfileError(f"[{table_name}] {key}: unknown key (known: {', '.join(known)})")
        default = getattr(cls(), key)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ProfileError(f"[{table_name}] {key}: must be a string")
        elif isinstance(default, int) and not isinstance(default, bool) and key not in ("max_amp_v", "max_freq_hz", "travel_m"):
            if not isinstance(value, int) or isinstance(value, bool):
                raise ProfileError(f"[{table_name}] {key}: must be an integer, got {value!r}")
        elif not _is_number(value) or not math.isfinite(value):
            raise ProfileError(f"[{table_name}] {key}: must be a finite number, got {value!r}")
        out[key] = value
    return out


_TABLES = {"stage": StageConfig, "plant": PlantParams, "sensor": SensorConfig, "device": DeviceConfig,
           "faults": FaultConfig, "planar_laser": LaserGeometry}
_PLANAR_ONLY = ("planar", "planar_laser", "camera")


def parse_profile(text: str, source: str = "<string>") -> DeviceProfile:
    """Parse profile TOML text; raises ProfileError naming the offending table and key."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"not valid TOML: {exc}") from None
    for table in doc:
        if table not in _TABLES and table not in ("effects", "planar", "camera"):
            raise ProfileError(f"[{table}]: unknown table (known: {', '.join(_TABLES)}, planar, camera, effects)")
    try:
        effects = effects_from_dict(doc.get("effects", {}))
    except ValueError as exc:
        raise ProfileError(str(exc)) from None
    parts: dict[str, Any] = {}
    for table, cls in _TABLES.items():
        values = _check_table(table, doc.get(table, {}), cls)
        try:
            parts[table] = cls(**values)
        except ValueError as exc:  # PlantParams range checks, message "plant.k must be > 0"
            raise ProfileError(_table_message(table, exc)) from None
    kind = parts["stage"].kind
    if kind not in STAGE_KINDS:
        raise ProfileError(f"[stage] kind: must be one of {', '.join(STAGE_KINDS)}, got {kind!r}")
    if kind != "planar":
        for table in _PLANAR_ONLY:
            if table in doc:
                raise ProfileError(f"[{table}]: only for a planar stage (add [stage] kind = \"planar\")")
    planar_raw = doc.get("planar", {})
    if not isinstance(planar_raw, dict):
        raise ProfileError("[planar] must be a table")
    try:
        parts["planar"] = PlanarParams.from_dict(planar_raw)
    except ValueError as exc:
        raise ProfileError(_table_message("planar", exc)) from None
    parts["camera"] = None
    if "camera" in doc:  # the camera module compiles numba kernels: imported only when used
        from idmbench.model.camera import CameraConfig

        try:
            parts["camera"] = CameraConfig.from_dict(doc["camera"])
        except ValueError as exc:
            raise ProfileError(_table_message("camera", exc)) from None
    if kind == "planar":
        try:
            effects.planar_plant(parts["planar"])
        except ValueError as exc:
            raise ProfileError(str(exc)) from None
    else:
        for e in effects:
            if hasattr(e, "apply_planar"):
                raise ProfileError(f"[effects.{e.name}] acts on the planar stage (add [stage] kind = \"planar\")")
    s, d, f = parts["sensor"], parts["device"], parts["faults"]
    if f.beam_block_axis not in AXES:
        raise ProfileError(f"[faults] beam_block_axis: must be one of {', '.join(AXES)}, got {f.beam_block_axis!r}")
    if s.optics_n not in OPTICS_N:
        raise ProfileError(f"[sensor] optics_n: must be one of {OPTICS_N}, got {s.optics_n}")
    if s.noise_m < 0:
        raise ProfileError(f"[sensor] noise_m: must be >= 0, got {s.noise_m}")
    if d.buffer_capacity < 256:
        raise ProfileError(f"[device] buffer_capacity: must be >= 256 samples, got {d.buffer_capacity}")
    if not 0 < d.max_amp_v <= V_MAX:
        raise ProfileError(f"[device] max_amp_v: must be in (0, {V_MAX:g}] V, got {d.max_amp_v}")
    if not 0 < d.max_freq_hz <= MAX_FREQ_HZ:
        raise ProfileError(f"[device] max_freq_hz: must be in (0, {MAX_FREQ_HZ:g}] Hz, got {d.max_freq_hz}")
    if not 0 < d.travel_m <= 1.0:
        raise ProfileError(f"[device] travel_m: must be in (0, 1] m, got {d.travel_m}")
    for key in ("beam_block_at_s", "crash_at_s", "stall_at_s"):
        if getattr(f, key) is not None and getattr(f, key) < 0:
            raise ProfileError(f"[faults] {key}: must be >= 0, got {getattr(f, key)}")
    for key in ("corrupt_rate", "drop_rate"):
        if not 0 <= getattr(f, key) < 0.5:
            raise ProfileError(f"[faults] {key}: must be in [0, 0.5), got {getattr(f, key)}")
    return DeviceProfile(stage=parts["stage"], planar=parts["planar"], planar_laser=parts["planar_laser"], camera=parts["camera"],
                         plant=parts["plant"], sensor=s, device=d, faults=f, effects=effects, source=source)


def _table_message(table: str, exc: ValueError) -> str:
    """A range check's "table.key must ..." as "[table] key: must ..."."""
    msg = str(exc)
    for prefix in (f"{table}.", f"[{table}] "):
        if msg.startswith(prefix):
            key, _, rest = msg[len(prefix):].partition(" ")
            return f"[{table}] {key.rstrip(':')}: {rest}"
    return f"[{table}] {msg}"


def load_profile(path: str | Path | None) -> DeviceProfile:
    """Load a profile file (None = the nominal bench)."""
    if path is None:
        return DeviceProfile()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProfileError(f"cannot read device profile {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ProfileError(f"device profile {p}: not UTF-8 text (byte {exc.start})") from None
    try:
        return parse_profile(text, source=str(p))
    except ProfileError as exc:
        raise ProfileError(f"device profile {p}: {exc}") from None
