"""The trained HLSM controller as a policy of the symbolic world (HLSM's agent loop).

At each subgoal the model sees the goal instruction, its own history of successful subgoals (type,
argument, 3-D mask) and the map built by the shared observation model along the path the agent
actually took (objects and the floor it has seen); it answers a type, an argument class and a 3-D
mask. It reads nothing else: no plan, no task type, no scene file. The world grounds the
mask to the observed instance with the most mass, explores if the class was never seen, navigates
and interacts (`alfredmat.sim.loop`). A failed subgoal is dropped from the history and the model
predicts again. Deterministic argmax by default; `sample=True` reproduces the reference code's
sampling (argument probabilities below 0.04 cut), seeded per episode so that runs are repeatable
and a resumed evaluation gives the same episodes.
"""

from __future__ import annotations

import zlib

import numpy as np

from alfredmat.alfred.geometry import GRID_XZ, GRID_Y
from alfredmat.alfred.vocab import STOP
from alfredmat.model.predict import PastSubgoal, StateView, SubgoalPredictor
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Observation, Subgoal

NUM_VOXELS = GRID_XZ * GRID_XZ * GRID_Y
HISTORY_MASK_FRACTION = 0.5  # voxels scoring at least this share of the best form the history mask


class ModelPolicy:
    """A SubgoalPredictor driving the symbolic world, one subgoal at a time."""

    observes = True

    def __init__(self, predictor: SubgoalPredictor, sample: bool = False, seed: int = 0,
                 min_arg_prob: float = 0.04) -> None:
        self.predictor = predictor
        self.sample, self.seed, self.min_arg_prob = sample, seed, min_arg_prob
        self._goal = ""
        self._rng: np.random.Generator | None = None

    def reset(self, ctx: EpisodeContext) -> None:
        """Start an episode: the goal sentence (the ids only seed sampling)."""
        self._goal = ctx.goal
        key = [self.seed, zlib.crc32(ctx.task_id.encode()), ctx.repeat_idx]
        self._rng = np.random.default_rng(key) if self.sample else None

    def next_subgoal(self, obs: Observation) -> Subgoal:
        """Predict the next subgoal from the goal, the successful history and the observed map."""
        history = [PastSubgoal(o.subgoal.action, o.subgoal.object_class, _mask_voxels(o.subgoal.mask))
                   for o in obs.history if o.success]
        if obs.seen is None:
            raise RuntimeError("ModelPolicy observes: the runner must build its map")
        vox, cls = obs.seen.voxels()
        state = StateView(vox.astype(np.int64), cls.astype(np.int64), obs.held_class,
                          obs.seen.floor_cells().astype(np.int64))
        pred = self.predictor.predict(self._goal, history, state, sample=self.sample, rng=self._rng,
                                      min_arg_prob=self.min_arg_prob)
        if pred.type == STOP:
            return STOP_SUBGOAL
        mask = np.zeros(NUM_VOXELS, dtype=np.float32)
        if len(pred.mask_voxels):
            mask[pred.mask_voxels] = pred.mask_scores
        return Subgoal(pred.type, pred.argument, mask=mask)


def _mask_voxels(mask: np.ndarray | None) -> np.ndarray:
    """The voxels of a predicted mask that enter the history (those near its best score)."""
    if mask is None or not mask.any():
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(mask >= HISTORY_MASK_FRACTION * mask.max()).astype(np.int64)
