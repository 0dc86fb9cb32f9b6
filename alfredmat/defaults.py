"""Defaults shared by torch-free modules (the report) and the training code."""

DEFAULT_EPSILON_RATIO = 0.03  # ε_m = r·‖φ_m‖_F; the calibration of docs/results/epsilon/README.md
