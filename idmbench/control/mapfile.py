"""The file form the step maps share (1-D step-size map, planar step table): CSV with a ``#``
metadata header, written atomically, read with one-line errors (:class:`StepMapError`).

    # <title>
    # freq_hz: 500            the metadata, one key a line, the step shapes' keys first
    # ...
    col1,col2,...             the header row, then one row per line
"""

from __future__ import annotations

import io
from pathlib import Path


class StepMapError(ValueError):
    """A step-size map that cannot be used (the message says why, and where)."""


SHAPE_KEYS = ("freq_hz", "settle_ticks", "average_ticks")  # how the steps were made: first in every map file


def header_text(title: str, first: dict, meta: dict, columns) -> str:
    """The ``#`` lines (``first``, then the ``meta`` keys not in it) and the column row."""
    buf = io.StringIO()
    buf.write(f"# {title}\n")
    for k, v in {**first, **{k: v for k, v in meta.items() if k not in first}}.items():
        buf.write(f"# {k}: {str(v).replace(chr(10), ' ')}\n")
    buf.write(",".join(columns) + "\n")
    return buf.getvalue()


def split_rows(text: str, required, source: str) -> tuple[dict[str, str], list[str], list[tuple[int, list[str]]]]:
    """Metadata (keys lower-case; ``#`` lines before the header row), the header (lower-case) and the
    data rows as ``(line number, stripped fields)``; StepMapError if a ``required`` column is missing."""
    meta: dict[str, str] = {}
    header: list[str] | None = None
    rows: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            key, sep, value = s[1:].partition(":")
            if sep and header is None:
                meta[key.strip().lower()] = value.strip()
            continue
        if header is None:
            header = [h.strip().lower() for h in s.split(",")]
            if any(c not in header for c in required):
                raise StepMapError(f"{source}: header must have columns {', '.join(required)} (line {lineno})")
            continue
        rows.append((lineno, [p.strip() for p in s.split(",")]))
    return meta, header or [], rows


def pop_shape(meta: dict[str, str], source: str, **more: int) -> tuple:
    """``(freq_hz, settle_ticks, average_ticks, *more)`` popped from ``meta`` (``more``: other integer
    keys with their defaults); StepMapError when freq_hz is missing or a value is not a number."""
    try:
        freq = float(meta.pop("freq_hz"))
        ints = [int(meta.pop("settle_ticks", 40)), int(meta.pop("average_ticks", 32))]
        ints += [int(meta.pop(k, d)) for k, d in more.items()]
    except KeyError:
        raise StepMapError(f"{source}: metadata lacks '# freq_hz: ...'") from None
    except ValueError:
        names = ", ".join(SHAPE_KEYS[1:] + tuple(more))
        raise StepMapError(f"{source}: freq_hz, {names} is not a number") from None
    return (freq, *ints)


def write_atomic(path: str | Path, text: str, what: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file (never a half-written map)."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
    except OSError as exc:
        raise StepMapError(f"cannot write {what} {p}: {exc.strerror or exc}") from None
    return p


def read_text(path: str | Path, what: str) -> tuple[str, str]:
    """The text of ``path`` and its name for messages."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8"), str(p)
    except OSError as exc:
        raise StepMapError(f"cannot read {what} {p}: {exc.strerror or exc}") from None
