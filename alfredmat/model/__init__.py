"""The HLSM subgoal model: encoders, heads, shard Dataset and collation (no file formats of runs here).

The names below load on first use (`alfredmat.util.lazy`): `alfredmat.model.config` is torch-free and is
read by the command line without the model."""

from alfredmat.condition import MODALITIES
from alfredmat.util.lazy import lazy_names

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
__getattr__ = lazy_names(__name__, {
    "config": ("ModelConfig",),
    "data": ("Batch", "Collator", "EpisodeDataset", "EpisodeSample", "build_episode"),
    "shards": ("ShardError", "SplitData", "load_split"),
    "subgoal": ("LossTerms", "Outputs", "SubgoalModel", "task_loss"),
})


def __dir__() -> list[str]:
    return sorted(__all__)

