"""The symbolic ALFRED world: THOR's interaction rules, lattice navigation, ALFRED's goal conditions,
the episode runner, an expert replay policy and the policy protocol (no simulator, no torch; the
evaluation job that runs it over a split is `alfredmat.evaluate`)."""
