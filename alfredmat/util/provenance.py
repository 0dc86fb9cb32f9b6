"""The provenance record: which command, code and library versions made an output.

One record for every job that writes a directory: train (config.toml's [record]), eval (run.json),
grid (each grid.json invocation) and report (provenance.json). Versions are read from the installed
package metadata, so recording them imports nothing (a grid or report process never loads torch).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from alfredmat.util.io import atomic_write_text

VERSIONED = ("torch", "transformers", "numpy")
CPUINFO = Path("/proc/cpuinfo")
# the vector extensions that decide which kernels oneDNN runs, and so how every sum rounds: one seed trained
# on CPUs that differ in these is two different runs (docs/results/regime2, sitting 23)
VECTOR_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")


def git(*args: str) -> str:
    """Output of a read-only git command in the source tree ('' when unavailable)."""
    try:
        return subprocess.run(["git", *args], cwd=Path(__file__).parent, capture_output=True, text=True,
                              timeout=10, check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return ""


def cpu() -> str:
    """The CPU's model name, core count and which of VECTOR_FLAGS it has ('-' for none)."""
    try:
        lines = CPUINFO.read_text().splitlines()
    except OSError:
        return f"{platform.processor() or platform.machine()}; {os.cpu_count()} cores"
    field = lambda key: next((ln.split(":", 1)[1].strip() for ln in lines if ln.split(":")[0].strip() == key), "")
    flags = field("flags").split()
    return f"{field('model name')}; {os.cpu_count()} cores; {' '.join(f for f in VECTOR_FLAGS if f in flags) or '-'}"


def record(output: str | Path | None = None) -> dict[str, str]:
    """Command line, commit, uncommitted changes to tracked files (`git status --porcelain`, one file a
    line; '' = clean), Python and library versions, and the CPU. Changes inside `output` (the directory being
    written, e.g. a committed report being rebuilt) are left out: they are the result, not the code."""
    return {"argv": " ".join(sys.argv), "git_commit": git("rev-parse", "HEAD"),
            "git_dirty": _dirty_outside(output), "python": sys.version.split()[0],
            **{p: _version(p) for p in VERSIONED}, "cpu": cpu()}


def _dirty_outside(output: str | Path | None) -> str:
    lines = git("status", "--porcelain", "--untracked-files=no").splitlines()
    top = git("rev-parse", "--show-toplevel") if output is not None else ""
    if top:
        out = Path(output).resolve()
        # "XY path" or "R  old -> new"; git() strips the first line's leading space, so split, not slice
        lines = [ln for ln in lines
                 if not (Path(top) / ln.split(maxsplit=1)[-1].split(" -> ")[-1]).resolve().is_relative_to(out)]
    return "\n".join(lines)


def write_record(directory: str | Path, name: str = "provenance.json") -> Path:
    """The record as DIR/NAME (JSON), for an output directory that has no config file of its own."""
    path = Path(directory) / name
    atomic_write_text(path, json.dumps(record(directory), indent=1) + "\n")
    return path
