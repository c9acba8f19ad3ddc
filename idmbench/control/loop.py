"""A move controller against a bench model: ``counts = step(codes)``, chunked between decisions.

The emulator's closed-loop core (firmware_sim/closed_loop.py) and the host model
(idmbench/experiment/goto.py) both run moves through :class:`MoveLoop`, so the two give the same
recording bit for bit. Chunking is exact: the model is chunking-invariant (the plant, the
effects' operators and the noise stream are all tick-ordered) and the controller's codes up to a
decision do not depend on what is read before it.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from idmbench.control.controller import SegmentedMove
from idmbench.model.sensor import encode_words


class MoveLoop:
    """Ticks of one move.

    Parameters
    ----------
    controller : the move
    step : the bench model: DA codes of the next ticks -> position counts at each tick's start
    invalid_from : tick of the move from which the laser word is invalid (a blocked beam), or None
    invalid_axis : the planar stage: which axis (0, 1, 2) is blocked; None: all of them
    """

    def __init__(self, controller: SegmentedMove, step: Callable[[np.ndarray], np.ndarray], invalid_from: int | None = None,
                 invalid_axis: int | None = None):
        self.controller = controller
        self.step = step
        self.invalid_from = invalid_from
        self.invalid_axis = invalid_axis

    @property
    def finished(self) -> bool:
        return self.controller.finished

    def advance(self, max_ticks: int) -> tuple[np.ndarray, np.ndarray]:
        """Run up to ``max_ticks`` ticks (fewer when the move ends); the words and codes of the ticks
        that were stored (a tick with an invalid word is not)."""
        ctl = self.controller
        words_out, codes_out = [], []
        left = int(max_ticks)
        while left > 0 and not ctl.finished:
            codes = ctl.pending()[:left].copy()
            counts = self.step(codes)
            valid = np.ones(counts.shape, dtype=bool)
            if self.invalid_from is not None and self.invalid_from < ctl.tick + len(codes):
                first = max(0, self.invalid_from - ctl.tick)
                if counts.ndim == 1 or self.invalid_axis is None:
                    valid[first:] = False
                else:
                    valid[first:, self.invalid_axis] = False
            words = encode_words(counts, valid)
            n = ctl.update_words(words)
            words_out.append(words[:n])
            codes_out.append(codes[:n])
            left -= len(codes)
        if not words_out:
            shape = (0,) if ctl.width == 1 else (0, ctl.width)
            return np.zeros(shape, np.uint32), np.zeros(shape, np.uint8)
        return np.concatenate(words_out), np.concatenate(codes_out)
