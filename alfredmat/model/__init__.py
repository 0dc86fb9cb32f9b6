"""The HLSM subgoal model: encoders, heads, shard Dataset and collation (no file formats of runs here)."""

from alfredmat.condition import MODALITIES
from alfredmat.model.config import ModelConfig
from alfredmat.model.data import Batch, Collator, EpisodeDataset, EpisodeSample, build_episode
from alfredmat.model.shards import ShardError, SplitData, load_split
from alfredmat.model.subgoal import LossTerms, Outputs, SubgoalModel, task_loss

__all__ = [
           "MODALITIES",
           "Batch",
           "Collator",
           "EpisodeDataset",
           "EpisodeSample",
           "LossTerms",
           "ModelConfig",
           "Outputs",
           "ShardError",
           "SplitData",
           "SubgoalModel",
           "build_episode",
           "load_split",
           "task_loss",
]
