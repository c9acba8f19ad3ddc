"""The public Python API of idmbench (docs/api.md); ``import idmbench`` exposes it lazily.

* :class:`Bench` (``Bench.open(...)``): a connected bench or the emulator; ``run``, ``goto``,
  ``balance``, ``identify``;
* :func:`sim`: a run on the host model; :func:`read_recording`: a recording CSV as numpy columns;
* :func:`identify`, :func:`diagnose`, :func:`track`, :func:`balance`: the analyses of the CLI.

Results carry the CLI's ``--json`` fields as attributes and return that object from ``as_dict()``.
"""

from idmbench.api.analysis import (
                                  balance,
                                  diagnose,
                                  identify,
                                  read_recording,
                                  sim,
                                  track,
)
from idmbench.api.bench import Bench
from idmbench.api.results import (
                                  BalanceResult,
                                  CalibrationResult,
                                  DiagnoseResult,
                                  Fields,
                                  GotoResult,
                                  IdentifyResult,
                                  PlotImage,
                                  Result,
                                  RunResult,
                                  TrackResult,
)

__all__ = ["Bench", "sim", "read_recording", "identify", "diagnose", "track", "balance", "Result", "RunResult",
           "GotoResult", "CalibrationResult", "IdentifyResult", "DiagnoseResult", "TrackResult", "BalanceResult", "Fields", "PlotImage"]
