"""Do two revisions compute the same thing? A grid, its evaluations and its report on a generated mini-ALFRED,
run by each revision in turn at the same path, compared file by file.

    python tools/same_results.py 3efe291 HEAD            # or WORKTREE for this checkout as it is

Each revision is checked out with `git worktree add --detach` (WORKTREE: this checkout) and runs, from its own
directory, `alfredmat synth` (4 rooms), `preprocess`, `grid` (HLSM and MAT l,g,s α = 2, seed 0, `--lm tiny`,
6 steps, both folds) and `report`, all in one scratch directory, which is then set aside. Compared: every
episodes.jsonl byte for byte, every results.json with its one clock field (`config.finished_at`) removed, the
report's report.csv and report.md byte for byte, and each cell's last checkpoint tensor by tensor (weights and
Adam state). Provenance files (run.json, config.toml's [record], identity.json) name the commit and the time and
are not compared. Prints one line per compared file, the first lines of a unified diff for a text file that
differs, and exits 1 when anything differs; `--keep DIR` keeps both revisions' outputs there.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

GRID = ["--perturb", "none", "--perturb", "l,g,s", "--alpha", "2", "--seeds", "0", "--jobs", "1",
        "--train-args", "--lm tiny --max-steps 6 --batch-size 2 --no-progress"]
CLOCK_FIELDS = ("finished_at",)


def checkout(repo: Path, rev: str, into: Path) -> Path:
    """A directory holding `rev` (WORKTREE: the repository itself)."""
    if rev == "WORKTREE":
        return repo
    subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "--quiet", str(into), rev], check=True)
    return into


def run_pipeline(src: Path, work: Path) -> None:
    """synth → preprocess → grid → report with `src`'s alfredmat, everything under `work`."""
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

    def alfredmat(*args: str) -> None:
        proc = subprocess.run([sys.executable, "-m", "alfredmat", *args], cwd=src, env=env, capture_output=True, text=True)
        if proc.returncode:
            raise SystemExit(f"same_results: {src}: alfredmat {args[0]} failed:\n{proc.stderr[-2000:]}")

    alfredmat("synth", "--out", str(work / "alfred"), "--scenes", "4", "--episodes-per-scene", "3", "--seed", "1")
    alfredmat("preprocess", "--alfred-root", str(work / "alfred"), "--out", str(work / "shards"), "--workers", "1")
    alfredmat("grid", "--out", str(work / "grid"), "--shards", str(work / "shards"), "--alfred-root", str(work / "alfred"),
              *GRID)
    cells = sorted(str(p) for p in (work / "grid" / "cells").iterdir())
    alfredmat("report", *cells, "--out", str(work / "report"))


def results_without_clock(path: Path) -> dict:
    data = json.loads(path.read_text())
    for key in CLOCK_FIELDS:
        data.get("config", {}).pop(key, None)
    return data


def checkpoint_tensors(run: Path) -> dict:
    import torch

    name = (run / "checkpoints" / "last").read_text().strip()
    payload = torch.load(run / "checkpoints" / name / "checkpoint.pt", map_location="cpu", weights_only=True)
    out = {f"model.{k}": v for k, v in payload["model"].items()}
    for pid, state in payload["optimizer"]["state"].items():
        out.update({f"adam.{pid}.{k}": v for k, v in state.items() if torch.is_tensor(v)})
    return out


def compare(a: Path, b: Path) -> list[str]:
    """One line per compared file; lines starting with DIFFER name what differs."""
    import torch

    lines = []
    for f in sorted(a.rglob("episodes.jsonl")):
        rel = f.relative_to(a)
        same = (b / rel).is_file() and f.read_bytes() == (b / rel).read_bytes()
        lines.append(f"{'same  ' if same else 'DIFFER'} {rel}")
    for f in sorted(a.rglob("results.json")):
        rel = f.relative_to(a)
        same = (b / rel).is_file() and results_without_clock(f) == results_without_clock(b / rel)
        lines.append(f"{'same  ' if same else 'DIFFER'} {rel}")
    for name in ("report.csv", "report.md"):
        rel = Path("report") / name
        same = (b / rel).is_file() and (a / rel).read_bytes() == (b / rel).read_bytes()
        lines.append(f"{'same  ' if same else 'DIFFER'} {rel}")
        if not same and (b / rel).is_file():
            diff = difflib.unified_diff((a / rel).read_text().splitlines(), (b / rel).read_text().splitlines(),
                                        "base", "new", lineterm="", n=0)
            lines += [f"    {line[:300]}" for line in list(diff)[:20]]
    for cell in sorted((a / "grid" / "cells").iterdir()):
        ta, tb = checkpoint_tensors(cell), checkpoint_tensors(b / "grid" / "cells" / cell.name)
        differ = sorted(k for k in ta.keys() | tb.keys() if k not in ta or k not in tb or not torch.equal(ta[k], tb[k]))
        lines.append(f"{'same  ' if not differ else 'DIFFER'} {cell.relative_to(a)} checkpoint ({len(ta)} tensors"
                     + (f"; differ: {', '.join(differ[:5])}" if differ else "") + ")")
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("base")
    p.add_argument("new")
    p.add_argument("--keep", type=Path, help="keep both revisions' outputs in this directory (base/, new/)")
    args = p.parse_args()
    repo = Path(subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True,
                               check=True).stdout.strip())
    with tempfile.TemporaryDirectory(prefix="same-results-") as tmp_s:
        tmp = Path(tmp_s)
        outputs = {}
        try:
            for key, rev in (("a", args.base), ("b", args.new)):
                src = checkout(repo, rev, tmp / f"src-{key}")
                run_pipeline(src, tmp / "work")  # the same path for both: paths inside the files agree
                outputs[key] = tmp / f"out-{key}"
                shutil.move(tmp / "work", outputs[key])
        finally:
            for key in ("a", "b"):
                if (tmp / f"src-{key}").exists():
                    subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tmp / f"src-{key}")])
        lines = compare(outputs["a"], outputs["b"])
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for key, name in (("a", "base"), ("b", "new")):
                shutil.copytree(outputs[key], args.keep / name, dirs_exist_ok=True)
    print("\n".join(lines))
    compared = [line for line in lines if not line.startswith("    ")]
    differ = sum(line.startswith("DIFFER") for line in compared)
    print(f"{args.base} vs {args.new}: {len(compared) - differ} of {len(compared)} compared files identical")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
