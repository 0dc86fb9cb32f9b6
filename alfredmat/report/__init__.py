"""`alfredmat report`: the paper's tables and plots, as a pure function of run directories.

    alfredmat report runs/grid/* --out report --format md,csv,tex

Reads each run's `config.toml` (method settings) and `eval/<split>/results.json` (per-episode
outcomes, ALFRED's layout); groups runs that differ only by seed; writes the Table 3 analog
(mean ± std over seeds, a 95% bootstrap interval over seeds and trials, the best per column
marked, and a paired bootstrap of the SR and GC differences against the HLSM baseline on the same
episodes beside a seed-level t-test, Holm-adjusted over each table's family of comparisons), the Fig. 4 analog (SR against α, PNG), the Table 4 analog (ground-truth counts and F1 per
subgoal type) and SR per task type; with evaluations under perception noise (eval-<profile>/), the
robustness table and plot; with evaluations under language profiles (eval-lang-<profile>/), the language
table and plot.

One module per job, each importing only those before it: `runs` (reading run directories), `bootstrap`
(intervals and paired differences over seeds and trials), `significance` (the seed-level t-test, Holm's
adjustment), `detectable` (the smallest detectable difference), `stats` (the tables they fill), `robustness`
(the table under perception noise), `render_tables` (csv, tex), `render_robustness` (the robustness section's
text), `render` (report.md), `language` (the same table over the language profiles), `plots` (PNGs), `build`
(`build_report`, `write_report`); `subgoals` (the closed-loop subgoal column) and `archive` (slim copies) beside
them. The names below are the package's API.
"""

from alfredmat.condition import Condition
from alfredmat.report.bootstrap import Cell, Draws, boot_draws
from alfredmat.report.build import FORMATS, archive_runs, build_report, write_report
from alfredmat.report.detectable import Detectable, detectable_difference
from alfredmat.report.plots import plot_alpha, plot_noise, plot_sr
from alfredmat.report.render import render_markdown
from alfredmat.report.render_robustness import render_robustness_csv, render_robustness_markdown
from alfredmat.report.render_tables import render_csv, render_tex
from alfredmat.report.robustness import Robustness, build_robustness
from alfredmat.report.runs import SPLITS, ReportError, Run, SplitOutcome, read_diagnostics, read_run
from alfredmat.report.significance import SeedTest, holm, seed_test
from alfredmat.report.stats import Report, Row, row_diagnostics

__all__ = ["FORMATS", "SPLITS", "Cell", "Condition", "Detectable", "Draws", "Report", "ReportError", "Robustness", "Row", "Run",
           "SplitOutcome", "archive_runs", "build_report", "build_robustness", "detectable_difference", "plot_alpha",
           "plot_noise", "plot_sr", "read_diagnostics", "read_run", "render_csv", "render_markdown",
           "render_robustness_csv", "render_robustness_markdown", "render_tex", "row_diagnostics", "write_report",
           "SeedTest", "boot_draws", "holm", "seed_test"]
