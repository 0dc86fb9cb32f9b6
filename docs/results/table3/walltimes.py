"""The table3 README's wall-time rows: a cell's median training seconds per step (the `seconds` of each
metrics.jsonl row; the full run directory, not committed) and its cell.json `seconds` (every grid
invocation of the cell added up; the slim copy in docs/results/cells/ has it).

    python docs/results/table3/walltimes.py runs/t3/cells/mat-gs-a7-s2 runs/t3/cells/hlsm-s2 ...
"""

import json
import statistics
import sys
from pathlib import Path

for arg in sys.argv[1:]:
    cell = Path(arg)
    metrics = cell / "metrics.jsonl"
    steps = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()] if metrics.is_file() else []
    per_step = [r["seconds"] for r in steps if "seconds" in r]
    median = f"{statistics.median(per_step):.2f}" if per_step else "—"
    seconds = json.loads((cell / "cell.json").read_text()).get("seconds", 0.0) if (cell / "cell.json").is_file() else 0.0
    print(f"| {cell.name} | {median} | {seconds / 60:.1f} min |")
