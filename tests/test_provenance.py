"""The provenance record's git_dirty: changes inside the directory being written are its output, not code."""

from __future__ import annotations

from alfredmat.util import provenance


def test_dirty_files_inside_the_output_directory_are_left_out(tmp_path, monkeypatch) -> None:
    # as git() returns it: stripped, so the first line has lost its leading space
    status = "M docs/results/table3/report.md\n M alfredmat/report/build.py\nR  a/old.md -> docs/results/table3/x.md"
    answers = {("status", "--porcelain", "--untracked-files=no"): status, ("rev-parse", "--show-toplevel"): str(tmp_path),
               ("rev-parse", "HEAD"): "abc"}
    monkeypatch.setattr(provenance, "git", lambda *args: answers[args])
    out = tmp_path / "docs" / "results" / "table3"
    assert provenance.record(out)["git_dirty"] == " M alfredmat/report/build.py"
    assert provenance.record()["git_dirty"] == status  # without an output directory every change counts
    assert provenance.record(tmp_path / "docs" / "results" / "table")["git_dirty"] == status  # a prefix is not a parent
