"""`alfredmat grid`: train + evaluate every cell of an ablation grid, resumably, in parallel or on a scheduler.

`config` (the settings: `GridConfig`, `CellSpec`, `SubmititConfig`, and `GridCommand`, the command's
options), `cells` (presets, specs, `grid_config`, a cell's directory, `cell_dir`), `local` (cells as local
processes, `--jobs` at a time), `scheduler` (`--launcher submitit`: one scheduler job per cell) and `table`
(the live table both show). The names below load on first use (`alfredmat.util.lazy`), so that the command
line reads `config` alone.
"""

from alfredmat.util.lazy import lazy_names

__all__ = ["EVAL_SPLITS", "PRESETS", "CellSpec", "GridCommand", "GridConfig", "LiveTable", "SubmititConfig",
           "cell_commands", "cell_dir", "cell_state", "cells_from_axes", "check_cells", "child_env", "eval_results",
           "grid_config", "integers", "read_spec", "record_invocation", "run_cell", "run_grid"]
__getattr__ = lazy_names(__name__, {
    "config": ("CellSpec", "GridCommand", "GridConfig", "SubmititConfig"),
    "cells": ("EVAL_SPLITS", "PRESETS", "cell_commands", "cell_dir", "cell_state", "cells_from_axes", "check_cells",
              "eval_results", "grid_config", "integers", "read_spec"),
    "local": ("child_env", "record_invocation", "run_cell", "run_grid"),
    "table": ("LiveTable",),
})


def __dir__() -> list[str]:
    return sorted(__all__)
