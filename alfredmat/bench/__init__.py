"""`alfredmat bench`: speed and memory figures, measured, never asserted in tests.

`preprocess` (episodes per second of `alfredmat preprocess`), `train` (a MAT step against a clean step,
and the CPU experiments' recipe in steps/s), `eval` (the evaluation's cost per episode, by profile and
mode) and `gpu` (the prepared check for a GPU machine: curves, diagnostics and timings against the CPU).
"""
