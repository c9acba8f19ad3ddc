"""Scripted bench sessions: an ordered list of idmbench commands with expectations on their JSON.

A session file (TOML)::

    name = "smoke"
    device = "configs/devices/nominal.toml"   # optional: profile for auto-spawned emulators
    limits = { max_amp_v = 100, max_freq_hz = 1000 }   # optional host safety limits
    [[step]]
    name = "forward"
    do = "run"
    args = { wave = "sawtooth", amp = 100, freq = 300, duty = 0.95, cycles = 40 }
    expect = { mean_step_m = [0.9e-6, 1.4e-6] }
    [[step]]
    name = "to-12um"
    do = "goto"                               # closed loop: targets and times with units
    args = { target = "12um", tol = "5nm", hold = "0.2s" }
    expect = { status = "settled", final_error_m = [-5e-9, 5e-9] }

``args`` use the command-line option names; ``expect`` keys are keys (dotted for nested ones) of
the command's ``--json`` object, each ``[min, max]`` or an exact value. Each step runs as its own
``python -m idmbench <do> ... --json`` process, so a crash in one step is an error of that step,
not of the session. This module parses, validates, runs and reports; it prints nothing.
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from idmbench import __version__
from idmbench.errors import ConfigError

STEP_COMMANDS = ("run", "sim", "identify", "diagnose", "characterize", "balance", "goto")
STEP_TIMEOUT_S = 1800.0
# where each command writes what it produces, so every file of the session lands in its folder
OUTPUT_OPTION = {"run": ("out", ".csv"), "sim": ("out", ".csv"), "identify": ("out", ".toml"),
                 "characterize": ("out", ""), "diagnose": ("report", ""), "balance": ("out", ".csv"),
                 "goto": ("out", ".csv")}


@dataclass(frozen=True)
class Expectation:
    key: str
    low: float | None = None
    high: float | None = None
    equals: Any = None

    def check(self, result: dict) -> tuple[bool, Any, str]:
        """(passed, actual value, message)."""
        value: Any = result
        for part in self.key.split("."):
            if isinstance(value, dict) and part in value:
                value = value[part]
            elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
                value = value[int(part)]
            else:
                return False, None, f"{self.key}: not in the result"
        if self.low is None and self.high is None:
            ok = value == self.equals
            return ok, value, f"{self.key} = {value!r}" + ("" if ok else f", expected {self.equals!r}")
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            return False, value, f"{self.key} = {value!r} is not a finite number"
        ok = self.low <= value <= self.high
        return ok, value, f"{self.key} = {value:.6g}" + ("" if ok else f" outside [{self.low:g}, {self.high:g}]")


@dataclass(frozen=True)
class Step:
    index: int
    name: str
    do: str
    args: dict
    expect: tuple[Expectation, ...]


@dataclass(frozen=True)
class Session:
    name: str
    path: Path
    device: str | None
    limits: dict
    steps: tuple[Step, ...]


def _parse_expect(where: str, raw: Any) -> tuple[Expectation, ...]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expect must be a table of key = [min, max] or key = value")
    out = []
    for key, v in raw.items():
        numeric_pair = isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if numeric_pair:
            if v[0] > v[1]:
                raise ConfigError(f"{where}: expect.{key} = [min, max] needs min <= max, got {v!r}")
            out.append(Expectation(key, float(v[0]), float(v[1])))
        else:
            out.append(Expectation(key, equals=v))
    return tuple(out)


def load_session(path: str | Path, known_options: Callable[[str], set[str] | None]) -> Session:
    """Parse and check a session file; ``known_options(do)`` gives a command's option names."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read session {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"session {p}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"session {p}: not valid TOML: {exc}") from None
    unknown = set(doc) - {"name", "device", "limits", "step", "description"}
    if unknown:
        raise ConfigError(f"session {p}: unknown key(s) {', '.join(sorted(unknown))}")
    steps_raw = doc.get("step", [])
    if not isinstance(steps_raw, list) or not steps_raw:
        raise ConfigError(f"session {p}: needs at least one [[step]]")
    device = doc.get("device")
    if device is not None:
        dev = (p.parent / device) if not Path(device).is_absolute() and not Path(device).exists() else Path(device)
        if not dev.exists():
            raise ConfigError(f"session {p}: device profile {device} not found")
        device = str(dev)
    limits = doc.get("limits", {})
    if not isinstance(limits, dict) or set(limits) - {"max_amp_v", "max_freq_hz"}:
        raise ConfigError(f"session {p}: limits takes max_amp_v and max_freq_hz")
    steps = []
    names = set()
    for i, raw in enumerate(steps_raw, 1):
        where = f"session {p}, step {i}"
        if not isinstance(raw, dict):
            raise ConfigError(f"{where}: must be a table")
        bad = set(raw) - {"name", "do", "args", "expect"}
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(bad))}")
        name = str(raw.get("name", f"step{i}"))
        if name in names:
            raise ConfigError(f"{where}: duplicate step name {name!r}")
        names.add(name)
        do = raw.get("do")
        if do not in STEP_COMMANDS:
            raise ConfigError(f"{where} ({name}): do must be one of {', '.join(STEP_COMMANDS)}, got {do!r}")
        options = known_options(do)
        if options is None:
            raise ConfigError(f"{where} ({name}): command {do!r} is not available in this idmbench")
        args = raw.get("args", {})
        if not isinstance(args, dict):
            raise ConfigError(f"{where} ({name}): args must be a table")
        for key in args:
            if key != "paths" and key.replace("_", "-") not in options:
                raise ConfigError(f"{where} ({name}): {do} has no option --{key.replace('_', '-')}")
        steps.append(Step(i, name, do, dict(args), _parse_expect(f"{where} ({name})", raw.get("expect", {}))))
    return Session(str(doc.get("name", p.stem)), p, device, dict(limits), tuple(steps))


def step_argv(session: Session, step: Step, out_dir: Path, known: set[str]) -> list[str]:
    """The command line of one step (``paths`` = positional arguments, e.g. recordings)."""
    argv = [step.do]
    args = dict(step.args)
    positional = args.pop("paths", [])
    if isinstance(positional, str):
        positional = [positional]
    if session.device and "device" in known and "device" not in args:
        args["device"] = session.device
    for key, value in session.limits.items():
        opt = {"max_amp_v": "max-amp", "max_freq_hz": "max-freq"}[key]
        if opt in known and opt.replace("-", "_") not in args:
            args[opt.replace("-", "_")] = value
    out_key, suffix = OUTPUT_OPTION[step.do]
    if out_key not in args and out_key.replace("_", "-") in known:
        args[out_key] = str(out_dir / f"{step.index:02d}-{step.name}{suffix}")
    for key, value in args.items():
        opt = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            if value:
                argv.append(opt)
        elif isinstance(value, list):
            for v in value:
                argv += [opt, str(v)]
        else:
            argv += [opt, str(value)]
    argv += [str(x) for x in positional]
    argv.append("--json")
    return argv


@dataclass
class StepResult:
    step: Step
    argv: list[str]
    status: str  # "passed" | "failed" | "error"
    duration_s: float
    result: dict | None = None
    checks: list[dict] = field(default_factory=list)
    message: str = ""


def run_step(session: Session, step: Step, out_dir: Path, known: set[str]) -> StepResult:
    argv = step_argv(session, step, out_dir, known)
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "idmbench", *argv], capture_output=True, text=True, timeout=STEP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return StepResult(step, argv, "error", time.monotonic() - t0, message=f"timed out after {STEP_TIMEOUT_S:.0f} s")
    dt = time.monotonic() - t0
    result = None
    try:
        result = json.loads(proc.stdout) if proc.stdout.strip() else None
    except json.JSONDecodeError:
        pass
    err_line = (proc.stderr.strip().splitlines() or [""])[-1]
    if proc.returncode != 0:  # a crash, a refused input or a bench fault: an error, not a failure
        return StepResult(step, argv, "error", dt, result, message=err_line or f"exit code {proc.returncode}")
    if result is None:
        return StepResult(step, argv, "error", dt, message="no JSON result on stdout")
    checks, failed = [], []
    for exp in step.expect:
        ok, value, msg = exp.check(result)
        checks.append({"key": exp.key, "passed": ok, "value": value, "message": msg})
        if not ok:
            failed.append(msg)
    return StepResult(step, argv, "failed" if failed else "passed", dt, result, checks, "; ".join(failed))


def junit_xml(session: Session, results: list[StepResult]) -> bytes:
    """JUnit XML: one testsuite, a testcase per step (failure = expectation, error = crash/fault)."""
    suite = ET.Element("testsuite", name=session.name, tests=str(len(results)),
                       failures=str(sum(r.status == "failed" for r in results)),
                       errors=str(sum(r.status == "error" for r in results)),
                       time=f"{sum(r.duration_s for r in results):.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=f"idmbench.session.{session.name}", name=r.step.name,
                             time=f"{r.duration_s:.3f}")
        if r.status == "failed":
            ET.SubElement(case, "failure", message=r.message).text = "\n".join(c["message"] for c in r.checks)
        elif r.status == "error":
            ET.SubElement(case, "error", message=r.message).text = "idmbench " + " ".join(r.argv)
        out = ET.SubElement(case, "system-out")
        out.text = json.dumps(r.result, indent=1) if r.result is not None else ""
    return ET.tostring(suite, encoding="utf-8", xml_declaration=True)


def manifest(session: Session, results: list[StepResult], out_dir: Path, started: str) -> dict:
    """Everything needed to audit and rerun the session."""
    import numpy

    device = next((r.result.get("device") for r in results if r.result and r.result.get("device")), None)
    return {
        "session": session.name, "file": str(session.path), "started": started, "out": str(out_dir),
        "versions": {"idmbench": __version__, "python": platform.python_version(), "numpy": numpy.__version__,
                     "platform": platform.platform()},
        "device_profile": session.device, "limits": session.limits, "device": device,
        "passed": all(r.status == "passed" for r in results),
        "steps": [{"name": r.step.name, "do": r.step.do, "args": r.step.args, "command": ["idmbench", *r.argv],
                   "status": r.status, "duration_s": round(r.duration_s, 3), "message": r.message,
                   "checks": r.checks, "result": r.result} for r in results],
    }
