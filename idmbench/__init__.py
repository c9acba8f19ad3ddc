"""idmbench: bench controller, emulator and model for piezoelectric stick-slip positioners.

From Python (docs/api.md)::

    import idmbench

    with idmbench.Bench.open() as bench:          # no port: starts the emulator
        r = bench.run(wave="sawtooth", amp=100, freq=300, cycles=40)
    r.mean_step_m, r.as_dict()                    # the fields of `idmbench run --json`

The names in ``__all__`` are the public API; they load on first use, so ``import idmbench``
stays fast (no numpy, numba, scipy, matplotlib or rich until a call needs them). Errors are
:mod:`idmbench.errors` (``IdmbenchError`` and its subclasses, each with ``retryable``).

Layers (enforced by tests/test_layering.py):

* ``idmbench.protocol`` and ``idmbench.model`` are pure: numpy (numba, scipy for the plant) and the standard library,
  no clocks, no I/O.
* ``firmware_sim`` (the device emulator) uses those two and nothing else of ``idmbench``.
* the rest of ``idmbench`` (transport, client, experiment, cli) never imports ``firmware_sim``.
"""

__version__ = "0.1.0"

_API = ("Bench", "sim", "read_recording", "identify", "diagnose", "track", "balance", "Result", "RunResult",
        "GotoResult", "CalibrationResult", "IdentifyResult", "DiagnoseResult", "TrackResult", "BalanceResult")
_ERRORS = ("IdmbenchError", "ConfigError", "UnknownOption", "RecordingError", "LinkError", "LinkTimeout", "LinkNoisy",
           "DeviceGone", "DeviceRefused", "BenchFault", "Interrupted", "CameraError", "TrackingError")

__all__ = list(("__version__",) + _API + _ERRORS + ("MoveFailed",))


def __getattr__(name: str):
    # PEP 562: the API loads on first use (idmbench --help must not pay for numpy and numba)
    if name == "diagnose":  # the subpackage of that name is callable: the API function (idmbench/diagnose/__init__.py)
        import idmbench.diagnose

        return idmbench.diagnose
    if name in _API:
        from idmbench import api

        return getattr(api, name)
    if name == "MoveFailed":  # a closed-loop move that ended failed (raised by Bench.goto)
        from idmbench.experiment.goto import MoveFailed

        return MoveFailed
    if name in _ERRORS:
        from idmbench import errors

        return getattr(errors, name)
    raise AttributeError(f"module 'idmbench' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
