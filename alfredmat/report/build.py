"""Building a report from run directories and writing it: the package's entry points."""

from __future__ import annotations

from pathlib import Path

from alfredmat.condition import Condition
from alfredmat.report.bootstrap import boot_draws
from alfredmat.report.gaps import build_gaps
from alfredmat.report.language import build_language, render_language_markdown
from alfredmat.report.plots import plot_alpha, plot_closed_loop, plot_noise, plot_sr
from alfredmat.report.render import render_markdown
from alfredmat.report.render_gaps import render_gaps_csv
from alfredmat.report.render_robustness import render_robustness_csv
from alfredmat.report.render_tables import render_csv, render_tex
from alfredmat.report.robustness import build_robustness
from alfredmat.report.runs import SPLITS, ReportError, Run, default_settings, read_run
from alfredmat.report.stats import Report, adjust_rows, per_type_split, row_stats
from alfredmat.report.subgoals import closed_loop_tables, render_closed_loop_csv
from alfredmat.util.io import atomic_write_text

FORMATS = ("md", "csv", "tex")


def _sort_key(c: Condition) -> tuple:
    return (not c.baseline, c.step != "literal", c.perturb != "l,g,s", c.optimizer != "mat", -len(c.perturb), c.perturb,
            c.alpha, c.epsilon_text)


def build_report(run_dirs: list[str | Path], baseline: str | None = None, primary: str | None = None) -> Report:
    """Read the runs and compute every table; a pure function of the directories' files.

    A directory that cannot be read (a cell still training, a broken results file) is left out and
    named in `skipped`, so a report of a running grid shows the finished cells. Every Δ and MDD is
    against HLSM, or against the row whose grid name (`Condition.name`, e.g. "mat-lgs-a7") is
    `baseline`: the ablation question (which perturbations matter) compares with the full MAT row.
    The robustness tables stay against HLSM.

    Each table's comparisons are one family, Holm-adjusted together. `primary` (a row's grid name)
    declares the run set's primary comparison, that row against the baseline on SR of the per-type
    split (valid unseen): it stays out of the family, reported unadjusted and first.
    """
    runs, skipped = [], []
    for d in run_dirs:
        try:
            runs.append(read_run(d))
        except ReportError as e:
            skipped.append(str(e))
    if run_dirs and not runs:
        raise ReportError(f"no readable run directory ({skipped[0]}" + (f", and {len(skipped) - 1} more)"
                                                                       if len(skipped) > 1 else ")"))
    splits = [s for s in SPLITS if any(s in r.splits for r in runs)]
    for r in runs:  # e.g. a cell evaluated on seen but not yet on unseen: one run, not one split, goes
        missing = ", ".join(f"eval/{s}/results.json" for s in splits if s not in r.splits)
        if missing:
            skipped.append(f"{r.path}: no {missing}")
    runs = [r for r in runs if all(s in r.splits for s in splits)]
    groups: dict[Condition, list[Run]] = {}
    for r in sorted(runs, key=lambda r: (r.path, r.seed)):
        groups.setdefault(r.condition, []).append(r)
    keys = {s: sorted(set.intersection(*(set(r.splits[s].success) for r in runs))) for s in splits}
    draws = {s: boot_draws(keys[s]) for s in splits if keys[s]}
    if baseline is None:
        base_cond = next((c for c in groups if c.baseline), None)
    else:
        base_cond = next((c for c in groups if c.name == baseline), None)
        if base_cond is None:
            names = ", ".join(sorted(c.name for c in groups)) or "none"
            raise ReportError(f"--baseline {baseline}: no row of that name among the runs (rows: {names})")
    base = groups[base_cond] if base_cond is not None else None
    rows = [row_stats(c, groups[c], base, splits, keys, draws) for c in sorted(groups, key=_sort_key)]
    first = None
    if primary is not None:
        cond = next((c for c in groups if c.name == primary), None)
        if cond is None or cond == base_cond:
            names = ", ".join(sorted(c.name for c in groups if c != base_cond)) or "none"
            raise ReportError(f"--primary {primary}: no compared row of that name among the runs (rows: {names})")
        split = per_type_split(splits)
        if split not in draws:
            raise ReportError(f"--primary {primary}: the runs have no common episodes on {split}")
        first = (cond, split, "SR")
    family = adjust_rows(rows, first)
    best = {}
    for s in splits:
        for m in ("SR", "GC"):
            if rows and s in draws:
                top = max(r.cells[s][m].mean for r in rows)
                best[(s, m)] = {r.condition for r in rows if r.cells[s][m].mean >= top - 1e-12}
    all_keys = sorted(set().union(*(r.settings for r in runs))) if runs else []
    defaults = default_settings()  # a setting a run's config.toml does not name: the run had its default
    values = {k: {r.settings.get(k, defaults.get(k, "—")) for r in runs} for k in all_keys}
    shared = {k: next(iter(v)) for k, v in values.items() if len(v) == 1}
    rep = Report(rows, {s: len(keys[s]) for s in splits}, best, shared, [k for k, v in values.items() if len(v) > 1],
                 skipped, baseline=base_cond.label if base_cond is not None else "", primary=first, family_size=family,
                 trials={s: d.n_trials for s, d in draws.items()})
    rep.gaps = build_gaps([(c.label, groups[c]) for c in sorted(groups, key=_sort_key)], base, rep.baseline,
                          keys, draws)
    rep.robustness = build_robustness(rep)
    rep.language = build_language(rep)
    rep.closed_loop = closed_loop_tables(rows)
    return rep


def archive_runs(rep: Report, dest: str | Path) -> list[Path]:
    """Slim, committable copies of the report's runs (`alfredmat.report.archive`), read back like the originals."""
    from alfredmat.report.archive import archive_run

    runs = [r for row in rep.rows for r in row.runs]
    return [archive_run(Path(r.path), Path(dest), r.diagnostics) for r in runs]


def write_report(rep: Report, out: str | Path, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Write a built report (`build_report`) in the given formats and its plots; returns the files."""
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ReportError(f"unknown format {bad[0]!r} (choose from {', '.join(FORMATS)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    renderers = {"md": _markdown, "csv": render_csv, "tex": render_tex}
    for f in formats:
        p = out / f"report.{f}"
        atomic_write_text(p, renderers[f](rep))
        written.append(p)
    for name, plot in (("sr.png", plot_sr), ("alpha.png", plot_alpha)):
        if plot(rep, out / name):
            written.append(out / name)
    if rep.gaps is not None and "csv" in formats:
        atomic_write_text(out / "gaps.csv", render_gaps_csv(rep.gaps))
        written.append(out / "gaps.csv")
    if rep.robustness is not None:
        if "csv" in formats:
            atomic_write_text(out / "robustness.csv", render_robustness_csv(rep.robustness))
            written.append(out / "robustness.csv")
        if plot_noise(rep.robustness, out / "noise.png"):
            written.append(out / "noise.png")
    if "csv" in formats and (closed := render_closed_loop_csv(rep.closed_loop)):
        atomic_write_text(out / "closed_loop.csv", closed)
        written.append(out / "closed_loop.csv")
    if plot_closed_loop(rep.closed_loop, out / "closed_loop.png"):
        written.append(out / "closed_loop.png")
    if rep.language is not None:
        if "csv" in formats:
            atomic_write_text(out / "language.csv", render_robustness_csv(rep.language))
            written.append(out / "language.csv")
        if plot_noise(rep.language, out / "language.png", "language profile", "reworded instructions"):
            written.append(out / "language.png")
    return written


def _markdown(rep: Report) -> str:
    """report.md: every table, the language section last."""
    return render_markdown(rep) + (render_language_markdown(rep.language) if rep.language is not None else "")


