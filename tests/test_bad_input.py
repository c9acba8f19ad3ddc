"""Bad input never gives a traceback: every reader of user files, fuzzed through the CLI entry.

Each reader is one :class:`Reader` row of READERS: a valid file and the command line that reads
it (cheap when the file is valid). hypothesis mutates the valid file (truncation, deleted and
repeated lines, tokens replaced by non-numbers / NaN / inf / huge values, dropped columns,
binary junk, other encodings, empty and huge files) and runs ``idmbench.cli.main.main`` in
process. Whatever it generates, the CLI either succeeds (exit 0: the mutation was still valid)
or exits non-zero with exactly one ``error:`` line on stderr that names the fuzzed file.

To cover a new reader or a new file layout (planar recordings, ``[stage]`` tables, ...), add a
row to READERS: the mutations and the assertion come for free.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_in_process import run_cli_in_process

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Reader:
    """A user-file reader reached through the CLI.

    valid : the text of a valid file
    argv : command line (without ``idmbench``) reading ``path``; ``tmp`` is a scratch folder
    suffix : file name suffix
    """

    valid: str
    argv: Callable[[Path, Path], list[str]]
    suffix: str


def _recording_text(n: int = 40) -> str:
    t = np.arange(n) / 20000.0
    v = 100.0 * (np.arange(n) % 67) / 66.0
    x = np.cumsum(np.full(n, 1e-9))
    rows = "".join(f"{a:.5f},{b:.4f},{c:.6e},{i}\n" for i, (a, b, c) in enumerate(zip(t, v, x)))
    return "# source: test\n# fs_hz: 20000\n# setup: idm\n# complete: true\nt_s,drive_v,x_m,da_code\n" + rows


def _planar_recording_text(n: int = 40) -> str:
    rows = "".join(f"{i / 20000:.5f},0.0000,{100 * (i % 67) / 66:.4f},{100 - 100 * (i % 67) / 66:.4f},0.000000e+00,"
                   f"{i * 1e-9:.6e},0.00000000e+00\n" for i in range(n))
    return "# stage: planar\n# fs_hz: 20000\n# complete: true\nt_s,drive1_v,drive2_v,drive3_v,x_m,y_m,theta_rad\n" + rows


PLANAR_DEVICE = ROOT / "configs" / "devices" / "planar.toml"

PROFILE = (ROOT / "configs" / "devices" / "hidden-tilt.toml").read_text(encoding="utf-8") + (
    "\n[sensor]\nnoise_m = 2e-9\n[device]\nbuffer_capacity = 4096\n[faults]\ncorrupt_rate = 0.0\n")

SESSION = """name = "fuzz"
limits = { max_amp_v = 100, max_freq_hz = 1000 }

[[step]]
name = "model"
do = "sim"
args = { wave = "sawtooth", amp = 100, freq = 300, duty = 0.95, cycles = 2 }
expect = { mean_step_m = [0.5e-6, 1.5e-6], samples = [100, 200] }
"""

MODEL = """# identified model
[plant]
M = 0.25
m = 0.05
k = 1.0e7
c = 200.0
mu = 0.3
"""

DA_TABLE = ", ".join(str(i * 8) for i in range(32)) + "\n255 128 0\n"

READERS: dict[str, Reader] = {
    # replayed through the model: reads every required column and the tick rate
    "recording": Reader(_recording_text(), lambda p, tmp: ["sim", "--drive", str(p), "--out", str(tmp / "replay.csv"),
                                                           "--json"], ".csv"),
    "device profile": Reader(PROFILE, lambda p, tmp: ["sim", "--device", str(p), "--cycles", "1", "--hold", "0",
                                                       "--out", str(tmp / "sim.csv"), "--json"], ".toml"),
    "session": Reader(SESSION, lambda p, tmp: ["session", "run", str(p), "--dry-run", "--json"], ".toml"),
    # the model file is read before the (missing) recording: a valid one ends at the recording
    "model file": Reader(MODEL, lambda p, tmp: ["identify", str(tmp / "missing.csv"), "--model", str(p)], ".toml"),
    "planar recording": Reader(_planar_recording_text(), lambda p, tmp: [
        "sim", "--device", str(PLANAR_DEVICE), "--drive", str(p), "--out", str(tmp / "replay.csv"), "--json"], ".csv"),
    "planar device profile": Reader(PLANAR_DEVICE.read_text(encoding="utf-8"), lambda p, tmp: [
        "sim", "--stage", "planar", "--device", str(p), "--move", "+y", "--cycles", "1", "--hold", "0", "--out", str(tmp / "sim.csv"),
        "--json"], ".toml"),
    "DA table": Reader(DA_TABLE, lambda p, tmp: ["sim", "--wave", "table", "--table", str(p), "--cycles", "1",
                                                 "--hold", "0", "--out", str(tmp / "sim.csv"), "--json"], ".txt"),
}

BAD_TOKENS = ["abc", "nan", "NaN", "inf", "-inf", "1e999", "-1e999", "", "-1", "0", "1e-400", "99999999999999999999",
              '"x"', "[", "]", "{", "=", ",", "é", "0x1F", "true", "1,2", "#", "\x00", "-0", "1.5", "300.0.1"]


@st.composite
def mutated(draw, valid: str) -> bytes:
    """A damaged version of ``valid`` (bytes: some damage is not even text)."""
    kind = draw(st.sampled_from(["edit"] * 6 + ["junk", "empty", "huge", "encoding"]))
    if kind == "junk":
        return draw(st.binary(min_size=1, max_size=400))
    if kind == "empty":
        return draw(st.sampled_from([b"", b"\n", b"\xef\xbb\xbf", b"   \n\n", b"#\n"]))
    if kind == "huge":
        line = draw(st.sampled_from(["1", "0.5,", "x", "[a]\n", "# c\n"]))
        return (valid + line * 200_000).encode()
    if kind == "encoding":
        enc = draw(st.sampled_from(["utf-16", "utf-32", "latin-1", "cp1252"]))
        return (valid.replace("source", "sourcé") + "# é ü\n").encode(enc, errors="replace")
    text = valid
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "del_line", "dup_line", "token", "token", "token", "column", "flip",
                                   "extra_field", "meta"]))
        lines = text.split("\n")
        if op == "truncate" and text:
            text = text[: draw(st.integers(0, len(text) - 1))]
        elif op == "del_line" and lines:
            del lines[draw(st.integers(0, len(lines) - 1))]
            text = "\n".join(lines)
        elif op == "dup_line" and lines:
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])
            text = "\n".join(lines)
        elif op == "token":
            spans = [m.span() for m in re.finditer(r"[^\s,=\[\]{}\"]+", text)]
            if spans:
                a, b = spans[draw(st.integers(0, len(spans) - 1))]
                text = text[:a] + draw(st.sampled_from(BAD_TOKENS)) + text[b:]
        elif op == "column":
            k = draw(st.integers(0, 4))
            text = "\n".join(",".join(f for j, f in enumerate(ln.split(",")) if j != k) if "," in ln else ln for ln in lines)
        elif op == "extra_field" and lines:
            i = draw(st.integers(0, len(lines) - 1))
            lines[i] += "," + draw(st.sampled_from(BAD_TOKENS + ["1", "2.5"]))
            text = "\n".join(lines)
        elif op == "meta":
            key = draw(st.sampled_from(["fs_hz", "stage", "setup", "complete", "optics_n", "cycles"]))
            text = f"# {key}: {draw(st.sampled_from(BAD_TOKENS + ['planar', '1e-9', '-20000']))}\n" + text
        elif op == "flip" and text:
            i = draw(st.integers(0, len(text) - 1))
            text = text[:i] + chr(draw(st.integers(1, 0x2FF))) + text[i + 1 :]
    raw = text.encode("utf-8", errors="surrogatepass")
    if draw(st.booleans()):  # binary junk inserted somewhere
        i = draw(st.integers(0, len(raw)))
        raw = raw[:i] + draw(st.binary(min_size=1, max_size=8)) + raw[i:]
    return raw


run_cli = run_cli_in_process


def assert_clear_outcome(reader: Reader, path: Path, tmp: Path) -> None:
    code, err = run_cli(reader.argv(path, tmp))
    if code == 0:
        return
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    if code == 2 and lines and lines[0].startswith("Usage:"):
        # click refused the argument itself (a folder for a file): its usage hint, then one Error line
        lines = [ln for ln in lines if ln.startswith("Error: ")]
        assert len(lines) == 1, f"exit {code}, stderr:\n{err}"
    else:
        assert code == 1 and len(lines) == 1 and lines[0].startswith("error: "), f"exit {code}, stderr:\n{err}"
    names = {path.name, "missing.csv"}  # the model file's row ends at its missing recording when valid
    assert any(n in lines[0] for n in names), f"error does not name {path.name}: {lines[0]}"


@pytest.mark.parametrize("name", list(READERS))
def test_valid_file_is_accepted(name, tmp_path):
    reader = READERS[name]
    path = tmp_path / f"input{reader.suffix}"
    path.write_text(reader.valid, encoding="utf-8")
    code, err = run_cli(reader.argv(path, tmp_path))
    if name == "model file":
        assert code == 1 and "missing.csv" in err  # got past the model file
    else:
        assert code == 0, err


@pytest.mark.parametrize("name", list(READERS))
def test_missing_and_unreadable_files(name, tmp_path):
    reader = READERS[name]
    missing = tmp_path / f"nothere{reader.suffix}"
    assert_clear_outcome(reader, missing, tmp_path)
    folder = tmp_path / f"afolder{reader.suffix}"
    folder.mkdir()
    assert_clear_outcome(reader, folder, tmp_path)


def _fuzz_case(name: str, fast: int):
    reader = READERS[name]

    @settings(max_examples=fast, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large])
    @given(raw=mutated(reader.valid))
    def case(tmp_path_factory, raw: bytes) -> None:
        tmp = tmp_path_factory.mktemp("fuzz")
        path = tmp / f"input{reader.suffix}"
        path.write_bytes(raw)
        assert_clear_outcome(reader, path, tmp)

    return case


EXAMPLES = {"recording": 50, "device profile": 30, "session": 25, "model file": 25, "DA table": 25, "planar recording": 40,
            "planar device profile": 25}


@pytest.mark.parametrize("name", list(READERS))
def test_damaged_file_is_one_clear_line(name, tmp_path_factory):
    _fuzz_case(name, EXAMPLES.get(name, 40))(tmp_path_factory)
