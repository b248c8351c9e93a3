"""Ground truth from video: frames -> outline -> centerline -> model fit -> ShapeDataset.

Imports OpenCV; nothing outside this package (and the ``tentacle label`` command body)
imports it, so ``import estimators`` stays light.
"""
