"""Host side of the camera: frame stacks (TIFF/PNG) and sub-pixel tracking of the plate (x, y, theta).

The emulated camera itself (target, optics, sensor, trigger) is pure numerics in
:mod:`idmbench.model.camera`. This package imports tifffile, scikit-image and OpenCV lazily, inside the
functions that need them, so ``idmbench --help`` stays fast.
"""
