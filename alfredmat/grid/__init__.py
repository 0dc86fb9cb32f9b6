"""`alfredmat grid`: train + evaluate every cell of an ablation grid, resumably, in parallel or on a scheduler.

`cells` (presets, specs, the cell type and its directory, `cell_dir`), `local` (cells as local processes,
`--jobs` at a time), `scheduler` (`--launcher submitit`: one scheduler job per cell) and `table` (the live
table both show).
"""

from alfredmat.grid.cells import (
    EVAL_SPLITS,
    PRESETS,
    CellSpec,
    GridConfig,
    cell_commands,
    cell_dir,
    cell_state,
    cells_from_axes,
    check_cells,
    eval_results,
    integers,
    read_spec,
)
from alfredmat.grid.local import child_env, record_invocation, run_cell, run_grid
from alfredmat.grid.table import LiveTable

__all__ = ["EVAL_SPLITS", "PRESETS", "CellSpec", "GridConfig", "LiveTable", "cell_commands", "cell_dir", "cell_state",
           "cells_from_axes", "check_cells", "child_env", "eval_results", "integers", "read_spec", "record_invocation",
           "run_cell", "run_grid"]
