"""The symbolic ALFRED world: THOR's interaction rules, lattice navigation, ALFRED's goal conditions,
an expert replay policy and the SR / GC / PLW evaluation (no simulator, no torch)."""
