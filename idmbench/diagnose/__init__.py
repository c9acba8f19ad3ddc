"""Diagnosis: where and why the nominal model and the recordings disagree (docs/diagnosis.md).

:mod:`~idmbench.diagnose.fitting` fits a model (nominal parameters plus at most a few effects)
to recordings by output error; :mod:`~idmbench.diagnose.locate` says where a residual lives;
:mod:`~idmbench.diagnose.engine` runs the whole procedure; :mod:`~idmbench.diagnose.report`
writes plots and a Markdown page. Only recordings and the model file are seen, never a device
profile.
"""
