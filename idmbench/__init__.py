"""idmbench: bench controller, emulator and model for piezoelectric stick-slip positioners.

Layers (enforced by tests/test_layering.py):

* ``idmbench.protocol`` and ``idmbench.model`` are pure: numpy (numba, scipy for the plant) and the standard library,
  no clocks, no I/O.
* ``firmware_sim`` (the device emulator) uses those two and nothing else of ``idmbench``.
* the rest of ``idmbench`` (transport, client, experiment, cli) never imports ``firmware_sim``.
"""

__version__ = "0.1.0"
