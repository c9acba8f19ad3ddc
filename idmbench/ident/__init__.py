"""System identification of the 1-D IDM bench (thesis Ch. 2.3), see docs/identification.md.

``identify(recordings, model)`` -> :class:`IdentResult`: k, c, d from piezo-rig recordings and
mu from IDM recordings, by output-error least squares on the exact simulated chain, with the
thesis's finite-difference WRLS reported beside them.
"""

from idmbench.ident.errors import IdentificationError
from idmbench.ident.estimate import IdentResult, identify, load_recordings
from idmbench.ident.modelfile import load_model, write_model

__all__ = ["IdentificationError", "IdentResult", "identify", "load_recordings", "load_model", "write_model"]
