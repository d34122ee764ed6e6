"""Readers for the published datasets (read-only, never copied into the repository).

- :mod:`autotight_ros.datasets.starrynight`: the starrynight stereo dataset (``dataset3.mat``).
- :mod:`autotight_ros.datasets.starloc`: STAR-loc stereo/UWB runs.
"""
