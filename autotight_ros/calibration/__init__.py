"""Noise calibration from post-fit residuals (issue 11)."""
