"""The symbolic ALFRED world: THOR's interaction rules, lattice navigation, ALFRED's goal conditions,
the episode runner, an expert replay policy and the policy protocol (no simulator, no torch; the
evaluation job that runs it over a split is `alfredmat.evaluate`)."""

# The world's rules, numbered: a change that alters what a replay of the expert or an episode holds (maps,
# object positions, goal checks) takes the next number. Shard manifests record the number they were made
# with, and evaluation refuses shards of another world (docs/evaluation.md, "World versions").
#   1  before numbering (a put object rests at its receptacle's pivot)
#   2  a put object rests at its receptacle's landing height (sim/actions.py, `landing_height`)
WORLD_VERSION = 2
