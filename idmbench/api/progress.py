"""Progress of long API calls, without rich or tqdm.

``progress=`` of an API call takes:

* ``None`` (default): a bar in Jupyter (an HTML ``<progress>`` element updated in place),
  nothing elsewhere (scripts and Bluesky plans stay quiet);
* ``True``: the bar in Jupyter, else one line on stderr rewritten in place;
* ``False``: nothing;
* a callable ``progress(done, total, what)``: called as the call advances (``done`` and ``total``
  in the call's own units: ticks of a run, frames of a track, steps of a diagnosis; ``what``
  says what is running).
"""

from __future__ import annotations

import html
import sys
import time
from typing import Callable

Callback = Callable[[int, int, str], None]


def in_jupyter() -> bool:
    """True inside a Jupyter kernel (IPython with a kernel attached)."""
    if "ipykernel" not in sys.modules:
        return False
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


class _Display:
    """A throttled bar: HTML in Jupyter, a rewritten stderr line elsewhere."""

    def __init__(self, jupyter: bool, min_interval_s: float = 0.1):
        self.jupyter = jupyter
        self.min_interval_s = min_interval_s
        self._last = 0.0
        self._handle = None
        self._shown_text = False

    def __call__(self, done: int, total: int, what: str) -> None:
        now = time.monotonic()
        final = total and done >= total
        if not final and now - self._last < self.min_interval_s:
            return
        self._last = now
        frac = min(1.0, done / total) if total else 0.0
        if self.jupyter:
            from IPython.display import HTML, display

            body = HTML(f"<div><progress value='{frac:.3f}' max='1' style='width:40ex'></progress> "
                        f"{html.escape(what)} {done}/{total}</div>")
            if self._handle is None:
                self._handle = display(body, display_id=True)
            else:
                self._handle.update(body)
            return
        bar = "#" * int(round(frac * 30))
        sys.stderr.write(f"\r{what[:30]:<30} [{bar:<30}] {frac:6.1%}")
        sys.stderr.flush()
        self._shown_text = True

    def close(self) -> None:
        if self._shown_text:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._shown_text = False


class Progress:
    """What an API call reports its progress to (see the module docstring); a context manager."""

    def __init__(self, progress: bool | Callback | None, what: str):
        self.what = what
        if callable(progress) and not isinstance(progress, bool):
            self._cb, self._display = progress, None
        else:
            jupyter = in_jupyter()
            show = jupyter if progress is None else bool(progress)
            self._display = _Display(jupyter) if show else None
            self._cb = self._display

    def update(self, done: int, total: int, what: str | None = None) -> None:
        if self._cb is not None:
            self._cb(int(done), int(total), what or self.what)

    def ticks(self) -> Callable[[int, int], None] | None:
        """A ``(done, total)`` callback for the runner (None when nothing listens)."""
        return None if self._cb is None else (lambda done, total: self.update(done, total))

    def steps(self) -> Callable[[str, int, int], None] | None:
        """A ``(what, i, n)`` callback for plans and the diagnosis."""
        return None if self._cb is None else (lambda what, i, n: self.update(i, n, what))

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        if self._display is not None:
            self._display.close()
