"""The reference C code of docs/protocol.md section 10, compiled with gcc, against the Python
encoder and decoder: same wire bytes for the same frames, same frames (or drops) for the same
bytes, including damaged ones. Skipped where no C compiler is installed."""

from __future__ import annotations

import random
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from idmbench.protocol import FrameDecoder, encode_frame

DOC = Path(__file__).resolve().parent.parent / "docs" / "protocol.md"
CC = shutil.which("gcc") or shutil.which("cc")

HARNESS = r"""
#include <stdio.h>
#include <string.h>

static uint16_t payload[MAX_PAYLOAD], body[MAX_BODY], wire[MAX_BODY + MAX_BODY / 254 + 3];
static char line[3 * (MAX_BODY + 64) * 2];
static cobs_rx_t rx;

static uint16_t parse_hex(const char *p, uint16_t *out) {
    uint16_t n = 0; unsigned v;
    while (sscanf(p, "%2x", &v) == 1) { out[n++] = (uint16_t)v; p += 2; }
    return n;
}

int main(void) {
    while (fgets(line, sizeof line, stdin)) {
        if (line[0] == 'E') {                       /* E type seq payloadhex: print the wire bytes */
            unsigned type, seq; int off = 0;
            sscanf(line + 2, "%u %u %n", &type, &seq, &off);
            uint16_t n = parse_hex(line + 2 + off, payload);
            uint16_t len = body_build((uint16_t)type, (uint16_t)seq, payload, n, body);
            uint16_t enc = cobs_encode(body, len, wire + 1);
            printf("00");
            for (uint16_t i = 0; i < enc; i++) printf("%02x", wire[1 + i]);
            printf("00\n");
        } else if (line[0] == 'D') {                /* D wirehex: print each accepted frame */
            uint16_t n = parse_hex(line + 2, wire);
            for (uint16_t i = 0; i < n; i++) {
                int16_t r = cobs_rx_byte(&rx, wire[i]);
                uint16_t type, seq, plen;
                if (r > 0 && body_parse(rx.buf, (uint16_t)r, &type, &seq, &plen)) {
                    printf("F %u %u ", type, seq);
                    for (uint16_t k = 0; k < plen; k++) printf("%02x", rx.buf[HEADER_SIZE + k]);
                    printf(" ");
                }
            }
            printf(".\n");
        }
        fflush(stdout);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def c_reference(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## 10. Reference C code") : text.index("## 11.")]
    blocks = re.findall(r"```c\n(.*?)```", section, re.S)
    assert len(blocks) >= 2, "section 10 lost its C code"
    d = tmp_path_factory.mktemp("cref")
    src = d / "ref.c"
    src.write_text("\n".join(blocks) + HARNESS)
    exe = d / "ref"
    subprocess.run([CC, "-std=c99", "-O1", "-Wall", "-Werror", "-o", str(exe), str(src)], check=True,
                   capture_output=True, text=True)
    proc = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def ask(cmd: str) -> str:
        proc.stdin.write(cmd + "\n")
        proc.stdin.flush()
        return proc.stdout.readline().strip()

    yield ask
    proc.stdin.close()
    proc.wait(5)


def _frames() -> list[tuple[int, int, bytes]]:
    rng = random.Random(13)
    out = [(0x06, 0x012A, b""), (0x09, 0x2B, bytes.fromhex("00100000000000004006 0000")), (0x85, 0xFFFF, bytes(300)),
           (0x01, 0, b"\x01" * 254), (0x01, 0x0100, b"\x01" * 253), (0x85, 65535, bytes(rng.randrange(1, 256) for _ in range(8192)))]
    for _ in range(60):
        n = rng.choice([0, 1, 5, 253, 254, 255, 508, rng.randrange(0, 3000)])
        payload = bytes(rng.choice([0, 1, 255, rng.randrange(256)]) for _ in range(n))
        out.append((rng.randrange(256), rng.randrange(65536), payload))
    return out


def test_c_encoder_gives_the_python_wire_bytes(c_reference) -> None:
    for msg_type, seq, payload in _frames():
        assert c_reference(f"E {msg_type} {seq} {payload.hex()}") == encode_frame(msg_type, seq, payload).hex()


def _python_frames(wire: bytes) -> str:
    dec = FrameDecoder()
    dec.receive_data(wire)
    parts = []
    while (f := dec.next_frame()) is not None:
        parts.append(f"F {f.msg_type} {f.seq} {f.payload.hex()} ")
    return "".join(parts) + "."


def test_c_decoder_accepts_and_drops_what_python_does(c_reference) -> None:
    rng = random.Random(7)
    frames = _frames()
    for trial in range(150):
        chosen = rng.sample(frames, 3)
        wire = bytearray(b"".join(encode_frame(t, s, p) for t, s, p in chosen))
        for _ in range(rng.choice([0, 0, 1, 3])):  # damage: flips, drops, inserts
            i = rng.randrange(len(wire))
            op = rng.randrange(3)
            if op == 0:
                wire[i] ^= rng.randrange(1, 256)
            elif op == 1:
                del wire[i]
            else:
                wire.insert(i, rng.randrange(256))
        wire = bytes(wire) + b"\x00"  # end whatever frame the damage left open, on both sides
        assert c_reference(f"D {wire.hex()}") == _python_frames(wire), trial
