"""The provenance record: git_dirty leaves out the directory being written (its output, not code); the CPU is named."""

from __future__ import annotations

from pathlib import Path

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


def test_the_record_names_the_cpu_and_its_vector_extensions(tmp_path: Path, monkeypatch) -> None:
    """Two CPUs that differ in AVX-512 train one seed differently, so the record must tell them apart."""
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 fma avx512f avx512_bf16 xsave\n\n"
                    "processor\t: 1\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 fma avx512f avx512_bf16 xsave\n")
    monkeypatch.setattr(provenance, "CPUINFO", info)
    monkeypatch.setattr(provenance.os, "cpu_count", lambda: 2)
    assert provenance.record()["cpu"] == "AMD EPYC; 2 cores; avx2 avx512f avx512_bf16"
    info.write_text("model name\t: Old Xeon\nflags\t\t: fpu sse2 sse4_2\n")
    assert provenance.cpu() == "Old Xeon; 2 cores; -"
    monkeypatch.setattr(provenance, "CPUINFO", tmp_path / "absent")
    assert "2 cores" in provenance.cpu()
