"""`alfredmat synth`: a procedurally generated mini-ALFRED in ALFRED's own on-disk format.

Modules: spec (what rooms are made of), rooms (layout, statics, poses), world (state, placement),
navigation (lattice paths), views (camera checks, masks), expert (subgoals → low actions), tasks
(task sampling and scripts), language (instructions), writer (files, `run`).
"""

from alfredmat.util.lazy import lazy_names

__all__ = ["SynthConfig", "run"]
__getattr__ = lazy_names(__name__, {"config": ("SynthConfig",), "writer": ("run",)})  # config: no numpy
