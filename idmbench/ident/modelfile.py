"""Model files: the ``[plant]`` table of a device profile (docs/identification.md).

``identify --out FILE.toml`` writes one; ``--model FILE`` reads one, and any device profile is
a model file too (only its ``[plant]`` table is used). The identification details go in
comments, so the file stays a valid device profile for ``sim``/``run --device``.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from idmbench.errors import ConfigError
from idmbench.model.params import PlantParams
from idmbench.model.profile import ProfileError, load_profile

_UNITS = {"M": "kg", "m": "kg", "k": "N/m", "c": "N s/m", "mu": "-", "g": "m/s^2", "d": "m/V",
          "amp_cutoff_hz": "Hz"}


def load_model(path: str | Path | None) -> PlantParams:
    """The plant parameters of a model file or device profile (None: the nominal bench)."""
    if path is None:
        return PlantParams()
    try:
        return load_profile(path).plant
    except ProfileError as exc:
        raise ConfigError(str(exc).replace("device profile", "model file", 1)) from None


def model_effects(path: str | Path | None) -> list[str]:
    """Names of the ``[effects.*]`` tables of a model file (identify fits the nominal model
    and does not use them; the caller warns)."""
    if path is None:
        return []
    try:
        return [e.name for e in load_profile(path).effects]
    except ProfileError as exc:
        raise ConfigError(str(exc).replace("device profile", "model file", 1)) from None


def model_toml(result, sources: list[str]) -> str:
    """TOML text of the identified model (``result``: an IdentResult)."""
    p = result.model
    lines = [
        f"# idmbench identify, {_dt.datetime.now().isoformat(timespec='seconds')}",
        f"# from {len(sources)} recording(s): {', '.join(sources)}",
        f"# method: {result.method}",
        f"# fit rms {result.fit_rms_m:.4g} m, noise floor "
        + (f"{result.noise_floor_m:.4g} m" if result.noise_floor_m else "unknown"),
        "",
        "[plant]",
    ]
    for name in PlantParams.field_names():
        value = float(getattr(p, name))
        if name in result.params:
            note = f"identified, stderr {result.stderr[name]:.3g} {_UNITS[name]}"
        else:
            note = "from the model"
        lines.append(f"{name} = {value!r}  # {_UNITS[name]}, {note}")
    return "\n".join(lines) + "\n"


def write_model(path: str | Path, result, sources: list[str]) -> Path:
    """Write the model file atomically; raises ConfigError if it cannot."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(model_toml(result, sources), encoding="utf-8")
        tmp.replace(path)
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
