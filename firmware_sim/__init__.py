"""firmware_sim: emulator of the bench's DSP (TMS320LF2407A) and the hardware behind it.

Layers: :mod:`firmware_sim.dsp` (the tick loop: laser word -> check -> buffer -> DA -> plant),
:mod:`firmware_sim.session` (the protocol's device side: requests in, replies out, no I/O),
:mod:`firmware_sim.shell` (pty / TCP I/O and the event loop), :mod:`firmware_sim.__main__` (CLI).
Uses :mod:`idmbench.protocol` and :mod:`idmbench.model` only.
"""
