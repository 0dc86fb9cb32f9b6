"""Defaults shared by the training code and the modules that read its runs (the report)."""

DEFAULT_EPSILON_RATIO = 0.03  # ε_m = r·‖φ_m‖_F; the calibration of docs/results/epsilon/README.md
