"""`alfredmat train`: the HLSM subgoal model with MAT (or a baseline) on preprocessed shards.

    alfredmat train --shards shards/train --out runs/mat --lm tiny --perturb l,g,s --alpha 7

Single process or `torchrun --nproc_per_node N -m alfredmat train ...` (gloo on CPU, nccl on GPU).
The run directory holds config.toml (written before training starts), metrics.jsonl (one object per
step), the tiny LM's tokenizer under lm/, and checkpoints/step_NNNNNNNN/checkpoint.pt with a `last`
pointer. Checkpoints are self-describing: `load_checkpoint` rebuilds model and tokenizer from one file.

One module per job: `config` (the settings and their loader), `dist` (torchrun's process group),
`checkpoint` (every checkpoint read and write), `rundir` (config.toml, metrics.jsonl, lm/) and
`loop` (the optimiser, the data order, the steps and `run`). The names below are the package's API;
they load on first use (`alfredmat.util.lazy`), so that the torch-free `config` is read by the command
line without torch.
"""

from alfredmat.util.lazy import lazy_names

__all__ = ["CHECKPOINT_FORMAT", "DataConfig", "Dist", "LMSettings", "LoadedCheckpoint", "OptimConfig", "TrainConfig",
           "TrainState", "allreduce_gradients", "config_from_dict", "epoch_batches", "learning_rates",
           "load_checkpoint", "load_predictor", "make_optimizer", "read_checkpoint", "resolve_checkpoint",
           "resolve_config", "run", "save_checkpoint", "setup_distributed"]
__getattr__ = lazy_names(__name__, {
    "checkpoint": ("CHECKPOINT_FORMAT", "LoadedCheckpoint", "TrainState", "load_checkpoint", "load_predictor",
                   "read_checkpoint", "resolve_checkpoint", "save_checkpoint"),
    "config": ("DataConfig", "LMSettings", "OptimConfig", "TrainConfig", "config_from_dict", "resolve_config"),
    "dist": ("Dist", "allreduce_gradients", "setup_distributed"),
    "loop": ("epoch_batches", "learning_rates", "make_optimizer", "run"),
})


def __dir__() -> list[str]:
    return sorted(__all__)
