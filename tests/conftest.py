"""Shared fixtures: the real ALFRED data from ../shared/alfred, unpacked once into a cache.

Tests that need the real data FAIL (not skip) when CI=true and ../shared/alfred is missing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_ALFRED = REPO.parent / "shared" / "alfred"
CACHE = Path(os.environ.get("ALFREDMAT_TEST_CACHE", REPO / ".cache" / "test-data"))


def pytest_configure(config: pytest.Config) -> None:
    """Deterministic, single-threaded numerics in every test process; caches (the static-object
    inventory) inside the checkout, not in the user's home."""
    os.environ.setdefault("ALFREDMAT_CACHE", str(REPO / ".cache" / "alfredmat"))
    try:
        import torch

        torch.set_num_threads(1)
        torch.manual_seed(0)
    except ImportError:  # the domain-layer tests do not need torch
        pass


def _unpack(train: bool) -> Path:
    script = SHARED_ALFRED / "unpack.py"
    if not script.exists():
        msg = f"the real ALFRED data is missing: {SHARED_ALFRED} (see ../shared/alfred/README.md)"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    dest = CACHE / "alfred"
    cmd = [sys.executable, str(script), str(dest)] + (["--train"] if train else [])
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return dest


@pytest.fixture(scope="session")
def alfred_root() -> Path:
    """An ALFRED root with valid_*, tests_*, splits and layouts (train not guaranteed)."""
    return _unpack(train=False)


@pytest.fixture(scope="session")
def alfred_root_train() -> Path:
    """An ALFRED root that includes the train split (~1.3 GB unpacked, ~10 s)."""
    return _unpack(train=True)


@pytest.fixture(scope="session")
def valid_shards(alfred_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """valid_seen + valid_unseen preprocessed once per test session."""
    from alfredmat.preprocess.run import PreprocessConfig, run

    out = tmp_path_factory.mktemp("shards")
    run(PreprocessConfig(str(alfred_root), str(out), ("valid_seen", "valid_unseen"), workers=2,
                         show_progress=False))
    return out


@pytest.fixture(scope="session")
def synthetic_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small random split in the shard format (alfredmat.model.synthetic), written once per session."""
    from alfredmat.model.synthetic import write_synthetic_split

    return write_synthetic_split(tmp_path_factory.mktemp("synthetic_shards") / "train", n_trajectories=12, seed=0)


@pytest.fixture(scope="session")
def tiny_alfred(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A generated mini-ALFRED root (alfredmat synth) and its shards, for the grid tests (read only)."""
    from alfredmat.preprocess.run import PreprocessConfig
    from alfredmat.preprocess.run import run as preprocess
    from alfredmat.synth.writer import SynthConfig
    from alfredmat.synth.writer import run as synth

    base = tmp_path_factory.mktemp("grid-data")
    synth(SynthConfig(base / "alfred", scenes=4, episodes_per_scene=3, seed=1))
    preprocess(PreprocessConfig(str(base / "alfred"), str(base / "shards"), workers=1, show_progress=False))
    return base / "alfred", base / "shards"
