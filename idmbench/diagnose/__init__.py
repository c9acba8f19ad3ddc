"""Diagnosis: where and why the nominal model and the recordings disagree (docs/diagnosis.md).

:mod:`~idmbench.diagnose.fitting` fits a model (nominal parameters plus at most a few effects)
to recordings by output error; :mod:`~idmbench.diagnose.locate` says where a residual lives;
:mod:`~idmbench.diagnose.engine` runs the whole procedure; :mod:`~idmbench.diagnose.report`
writes plots and a Markdown page. Only recordings and the model file are seen, never a device
profile.
"""

import sys as _sys
import types as _types


class _DiagnoseModule(_types.ModuleType):
    """This package, callable: ``idmbench.diagnose(recordings, ...)`` is the public API's function
    (:func:`idmbench.api.analysis.diagnose`); the package name and the function name are the same."""

    def __call__(self, recordings, **options):
        from idmbench.api.analysis import diagnose

        return diagnose(recordings, **options)


_sys.modules[__name__].__class__ = _DiagnoseModule
