"""The language table: each row's SR / GC under each language profile, and what the rewording cost.

A run's evaluation with its own instructions is `eval/<split>/` (the profile `original`), under language
profile P `eval-lang-P/<split>/` (`alfredmat eval --language P`, `alfredmat grid --eval-language ...`).
The statistics are the robustness table's (report/robustness.py, with `original` as the reference in
place of the oracle): mean ± std over seeds, the seed-paired Δ to HLSM under the same profile, each
row's loss to the profile (original − P, per episode) and that loss against HLSM's. The loss to `blind`
is how far a row stands above the language-blind floor. How many episodes each profile actually
changed (results.json's `language`) is kept beside.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from alfredmat.alfred.language_profiles import PROFILE_ORDER
from alfredmat.alfred.vocab import TASK_TYPES
from alfredmat.report.render_robustness import DELTA_LEGEND, loss_markdown, profile_delta_markdown
from alfredmat.report.robustness import Robustness, build_robustness
from alfredmat.report.runs import SPLIT_NAMES, read_results, read_results_file
from alfredmat.report.stats import Report


@dataclass
class LanguageTable(Robustness):
    """The robustness table over the language profiles, with SR per task type under original and blind."""

    # (split, row index) → task type → (SR under original, SR under blind), means over the row's seeds
    floor: dict[tuple[str, int], dict[str, tuple[float, float]]] = field(default_factory=dict)


def language_dirs(run_dir: str | Path) -> dict[str, Path]:
    """Language profile name → the run's evaluation directory under it (eval/ is the original's)."""
    run_dir = Path(run_dir)
    out = {"original": run_dir / "eval"} if (run_dir / "eval").is_dir() else {}
    for d in sorted(run_dir.glob("eval-lang-*")):
        if d.is_dir():
            out[d.name.removeprefix("eval-lang-")] = d
    return out


def build_language(rep: Report) -> LanguageTable | None:
    """The language table of a built report; None when no run was evaluated under another wording."""
    table = build_robustness(rep, language_dirs, PROFILE_ORDER, "original")
    if table is None:
        return None
    rob = LanguageTable(**vars(table))
    rob.floor = _floor_by_type(rep, rob.splits)
    rob.noise = {}
    for prof in rob.profiles:
        vals = []
        for row in rep.rows:
            for r in row.runs:
                d = language_dirs(r.path).get(prof)
                for split in rob.splits:
                    f = d / split / "results.json" if d is not None else None
                    if f is None or not f.is_file():
                        continue
                    summary = read_results_file(f).get("language") or {}
                    vals.append(float(summary.get("changed_fraction", 0.0)))
        rob.noise[prof] = {"changed_fraction": float(np.mean(vals)) if vals else 0.0}
    return rob


def _floor_by_type(rep: Report, splits: list[str]) -> dict[tuple[str, int], dict[str, tuple[float, float]]]:
    """Per split and row whose every run has a blind evaluation: each task type's SR under original and
    under blind, on the episodes both have, averaged over the row's seeds."""
    out: dict[tuple[str, int], dict[str, tuple[float, float]]] = {}
    for split in splits:
        for i, row in enumerate(rep.rows):
            per_seed: dict[str, list[tuple[float, float]]] = {}
            for r in row.runs:
                blind_dir = language_dirs(r.path).get("blind")
                if blind_dir is None or not (blind_dir / split / "results.json").is_file() or split not in r.splits:
                    per_seed = {}
                    break
                orig, blind = r.splits[split], read_results(blind_dir / split / "results.json")
                keys = [k for k in orig.success if k in blind.success]
                for t in {orig.task_type[k] for k in keys}:
                    ks = [k for k in keys if orig.task_type[k] == t]
                    per_seed.setdefault(t, []).append((float(np.mean([orig.success[k] for k in ks])),
                                                       float(np.mean([blind.success[k] for k in ks]))))
            if per_seed:
                out[(split, i)] = {t: (float(np.mean([a for a, _ in v])), float(np.mean([b for _, b in v])))
                                   for t, v in per_seed.items() if len(v) == len(row.runs)}
    return out


def _floor_markdown(rob: LanguageTable, split: str) -> str:
    """SR per task type under original and blind: how far above the language-blind floor each row is."""
    rows = [i for i in range(len(rob.rows)) if (split, i) in rob.floor]
    if not rows:
        return ""
    types = [t for t in TASK_TYPES if any(t in rob.floor[(split, i)] for i in rows)]
    out = io.StringIO()
    out.write(f"\n#### Above the blind floor per task type, {SPLIT_NAMES[split]}: SR original / blind, % (mean over "
              "seeds)\n\n| method | " + " | ".join(types) + " |\n|" + "---|" * (len(types) + 1) + "\n")
    for i in rows:
        f = rob.floor[(split, i)]
        out.write(f"| {rob.rows[i].condition.label} | " + " | ".join(
            f"{100 * f[t][0]:.1f} / {100 * f[t][1]:.1f}" if t in f else "—" for t in types) + " |\n")
    return out.getvalue()


def render_language_markdown(rob: LanguageTable) -> str:
    """The language section of report.md."""
    out = io.StringIO()
    out.write("\n## Language: SR and GC under reworded instructions, %\n\n")
    out.write("`alfredmat eval --language P` (docs/evaluation.md, \"Language profiles\"): the controller reads a "
              "changed goal instruction, the world and the goal conditions are the trial's. " + DELTA_LEGEND
              + "| profile | episodes whose instruction changed |\n|---|---|\n")
    for prof in rob.profiles:
        out.write(f"| {prof} | {100 * rob.noise.get(prof, {}).get('changed_fraction', 0.0):.1f} % |\n")
    for split in rob.splits:
        out.write(profile_delta_markdown(rob, split))
        loss = loss_markdown(rob, split, "What the rewording cost", "original", (
            "; under `blind` it is how far the row stands above the language-blind floor. Δ loss = the row's loss − "
            "HLSM's at the same profile [95% interval] (p): **negative = the row loses less than HLSM**"))
        if not loss:
            continue
        out.write(loss)
        out.write(_floor_markdown(rob, split))
    return out.getvalue()
