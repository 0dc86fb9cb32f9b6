"""`alfredmat preprocess` on the real data: counts, geometry of masks and states, damage, resume."""

from __future__ import annotations

import collections
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from alfredmat.alfred.geometry import VoxelGrid, unflatten
from alfredmat.alfred.trajectory import parse_object_id
from alfredmat.alfred.vocab import CLASS_INDEX
from alfredmat.preprocess.manifest import Manifest
from alfredmat.preprocess.run import PreprocessConfig, run
from alfredmat.sim import WORLD_VERSION

EXPECTED = {
    "valid_unseen": (255, 821, {"PickupObject": 459, "PutObject": 404, "OpenObject": 291, "CloseObject": 294,
                                "ToggleObjectOn": 132, "ToggleObjectOff": 78, "SliceObject": 33, "Stop": 255}),
    "valid_seen": (251, 820, {"PickupObject": 470, "PutObject": 438, "OpenObject": 257, "CloseObject": 259,
                              "ToggleObjectOn": 100, "ToggleObjectOff": 71, "SliceObject": 41, "Stop": 251}),
}


def table(split_dir: Path, name: str):
    """All shards of one table as a pyarrow Table."""
    files = sorted(split_dir.glob(f"{name}-*.parquet"))
    return pq.ParquetDataset(files).read() if files else None


@pytest.mark.parametrize("split", ["valid_unseen", "valid_seen"])
def test_counts(valid_shards, split):
    n_traj, n_ann, per_action = EXPECTED[split]
    d = valid_shards / split
    m = Manifest.read(d)
    assert m.counts["trajectories"] == n_traj and m.counts["annotations"] == n_ann and not m.rejected
    assert table(d, "trajectories").num_rows == n_traj
    assert table(d, "annotations").num_rows == n_ann
    actions = collections.Counter(table(d, "subgoals").column("action").to_pylist())
    assert dict(actions) == per_action


def test_train_counts(alfred_root_train, tmp_path):
    reports = run(PreprocessConfig(str(alfred_root_train), str(tmp_path), ("train",), workers=2,
                                   show_progress=False))
    assert reports[0].counts["trajectories"] == 6574 and reports[0].counts["annotations"] == 21023
    assert not reports[0].rejected


def _grid(traj_row) -> VoxelGrid:
    return VoxelGrid(traj_row["grid_origin_x"], traj_row["grid_origin_z"])


def _subgoals_with_grid(split_dir: Path) -> list[dict]:
    trajs = {r["task_id"]: r for r in table(split_dir, "trajectories").to_pylist()}
    rows = table(split_dir, "subgoals").to_pylist()
    for r in rows:
        r["grid"] = _grid(trajs[r["task_id"]])
    return rows


def test_first_pickup_masks_hold_the_object(valid_shards):
    """For the first pickup of each object, its position lies within one voxel of mask_voxels."""
    near, sizes = [], []
    for split in ("valid_seen", "valid_unseen"):
        seen = set()
        for r in _subgoals_with_grid(valid_shards / split):
            key = (r["task_id"], r["argument_object_id"])
            if r["action"] != "PickupObject" or key in seen:
                continue
            seen.add(key)
            ix, iz, iy = r["grid"].cell(np.array([parse_object_id(r["argument_object_id"]).position]))
            mx, mz, my = unflatten(np.array(r["mask_voxels"]))
            cheb = np.maximum(np.maximum(abs(mx - ix[0]), abs(mz - iz[0])), abs(my - min(max(iy[0], 0), 9)))
            near.append(len(cheb) > 0 and cheb.min() <= 1)
            sizes.append(len(r["mask_voxels"]))
    frac, med = float(np.mean(near)), float(np.median(sizes))
    print(f"first pickups: {frac:.3f} within one voxel, median mask {med} voxels, n={len(near)}")
    assert frac >= 0.97 and med <= 12


def test_pickup_targets_are_in_the_state_map(valid_shards):
    """A pickup's target is in its subgoal's state map, or the subgoal is the first to need that class."""
    ok = total = in_map = 0
    for split in ("valid_seen", "valid_unseen"):
        needed: dict[str, set] = collections.defaultdict(set)
        for r in _subgoals_with_grid(valid_shards / split):
            if r["action"] != "PickupObject":
                if r["argument_class"]:
                    needed[r["task_id"]].add(r["argument_class"])
                continue
            total += 1
            cls = CLASS_INDEX[r["argument_class"]]
            present = cls in set(r["state_classes"])
            first = r["argument_class"] not in needed[r["task_id"]]
            needed[r["task_id"]].add(r["argument_class"])
            in_map += present
            ok += present or first
    print(f"pickup target class in the state map: {in_map / total:.3f}; in map or first need: {ok / total:.3f}")
    assert ok / total >= 0.99


# --- damaged input --------------------------------------------------------------------------------
def _mini_root(src: Path, dst: Path, n: int = 6) -> tuple[Path, list[str]]:
    """A small ALFRED root: the first n valid_unseen trajectories, copied so that they can be damaged."""
    splits = json.loads((src / "data/splits/oct21.json").read_text())
    entries = splits["valid_unseen"]
    tasks = list(dict.fromkeys(e["task"] for e in entries))[:n]
    for t in tasks:
        d = dst / "data/json_2.1.0/valid_unseen" / t
        d.mkdir(parents=True)
        shutil.copy(src / "data/json_2.1.0/valid_unseen" / t / "traj_data.json", d)
    (dst / "data/splits").mkdir(parents=True)
    keep = [e for e in entries if e["task"] in tasks]
    (dst / "data/splits/oct21.json").write_text(json.dumps({"valid_unseen": keep}))
    (dst / "gen").mkdir()
    os.symlink(src / "gen/layouts", dst / "gen/layouts")
    return dst, tasks


def _damage(root: Path, task: str, edit) -> None:
    p = root / "data/json_2.1.0/valid_unseen" / task / "traj_data.json"
    data = p.read_bytes()
    p.write_bytes(edit(data))


def _json_edit(fn):
    def edit(data: bytes) -> bytes:
        d = json.loads(data)
        fn(d)
        return json.dumps(d).encode()
    return edit


def _first_interaction(d: dict) -> dict:
    return next(la for la in d["plan"]["low_actions"] if "objectId" in la["api_action"])


DAMAGES = {
    "broken JSON": lambda b: b[: len(b) // 2],
    "empty file": lambda b: b"",
    "invalid UTF-8": lambda b: b.replace(b'"task_id"', b'"task_\xff_id"', 1),
    "missing key": _json_edit(lambda d: d["plan"].pop("low_actions")),
    "has type": _json_edit(lambda d: d["scene"].__setitem__("scene_num", "ten")),
    "unknown action": _json_edit(lambda d: d["plan"]["low_actions"][0]["discrete_action"].__setitem__("action", "Jump")),
    "outside the 300x300": _json_edit(lambda d: _first_interaction(d)["discrete_action"]["args"].__setitem__(
        "mask", [[89990, 50]])),
    "malformed objectId": _json_edit(lambda d: _first_interaction(d)["api_action"].__setitem__("objectId", "Apple|1|2")),
    "non-finite": lambda b: b.replace(b'"horizon": 30', b'"horizon": NaN', 1),
    "unknown scene": _json_edit(lambda d: d["scene"].__setitem__("scene_num", 9999)),
}


def test_damaged_trajectories_are_rejected_one_by_one(alfred_root, tmp_path):
    n = len(DAMAGES) + 3
    root, tasks = _mini_root(Path(alfred_root), tmp_path / "root", n=n)
    for task, edit in zip(tasks, DAMAGES.values()):
        _damage(root, task, edit)
    missing_file = tasks[len(DAMAGES)]
    (root / "data/json_2.1.0/valid_unseen" / missing_file / "traj_data.json").unlink()
    splits = json.loads((root / "data/splits/oct21.json").read_text())
    splits["valid_unseen"].append({"task": tasks[-1], "repeat_idx": 42})
    (root / "data/splits/oct21.json").write_text(json.dumps(splits))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "alfredmat", "preprocess", "--alfred-root", str(root), "--out",
                           str(out), "--splits", "valid_unseen", "--workers", "1"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("alfredmat: rejected")]
    assert len(lines) == len(DAMAGES) + 2
    m = Manifest.read(out / "valid_unseen")
    reasons = [r["reason"] for r in m.rejected]
    for key in DAMAGES:
        assert any(key in r for r in reasons), (key, reasons)
    assert any("missing" in r for r in reasons) and any("repeat_idx 42" in r for r in reasons)
    assert all(str(root) in r["path"] for r in m.rejected)
    assert m.counts["trajectories"] == 2  # the last two are intact (one has an extra bad split entry)
    strict = subprocess.run([sys.executable, "-m", "alfredmat", "preprocess", "--alfred-root", str(root), "--out",
                             str(tmp_path / "out2"), "--splits", "valid_unseen", "--workers", "1", "--strict"],
                            capture_output=True, text=True)
    assert strict.returncode == 1 and strict.stderr.strip().splitlines()[-1].startswith("Error:")


def _preprocessed_in_chunks(alfred_root, tmp_path: Path) -> tuple[PreprocessConfig, Path, dict[str, bytes]]:
    """Six valid_unseen trajectories preprocessed in chunks of two: the config, the split directory and its
    shards' bytes, for the resume tests to damage and rerun."""
    root, _ = _mini_root(Path(alfred_root), tmp_path / "root", n=6)
    cfg = PreprocessConfig(str(root), str(tmp_path / "out"), ("valid_unseen",), workers=1, chunk_size=2,
                           show_progress=False)
    run(cfg)
    d = tmp_path / "out" / "valid_unseen"
    return cfg, d, {p.name: p.read_bytes() for p in d.glob("*.parquet")}


def test_truncated_shard_is_redone(alfred_root, tmp_path):
    cfg, d, before = _preprocessed_in_chunks(alfred_root, tmp_path)
    victim = d / "subgoals-00001.parquet"
    victim.write_bytes(victim.read_bytes()[:100])
    run(cfg)
    assert {p.name: p.read_bytes() for p in d.glob("*.parquet")} == before


def test_a_chunk_of_an_older_world_is_redone(alfred_root, tmp_path):
    """A rerun keeps finished chunks only if they were replayed under this world's rules: a chunk whose record
    has no world version (made before the rules were numbered) is replayed again, though its shards read."""
    cfg, d, before = _preprocessed_in_chunks(alfred_root, tmp_path)
    record = d / ".chunks" / "chunk-00000.json"
    older = json.loads(record.read_text())
    assert older.pop("world_version") == WORLD_VERSION
    record.write_text(json.dumps(older))
    shutil.copy(d / "subgoals-00001.parquet", d / "subgoals-00000.parquet")  # readable, but another chunk's rows
    run(cfg)
    assert {p.name: p.read_bytes() for p in d.glob("*.parquet")} == before
    assert Manifest.read(d).world_version == WORLD_VERSION
    m = json.loads((d / "manifest.json").read_text())
    m.pop("world_version")
    (d / "manifest.json").write_text(json.dumps(m))
    assert Manifest.read(d).world_version == 1  # a manifest without the number is the world before numbering


def test_resume_after_kill_is_byte_identical(alfred_root, tmp_path):
    """Kill a run after its first chunk; the rerun ends with exactly the uninterrupted tables."""
    args = ["--alfred-root", str(alfred_root), "--splits", "valid_unseen", "--workers", "1", "--chunk-size", "16"]
    ref = tmp_path / "ref"
    subprocess.run([sys.executable, "-m", "alfredmat", "preprocess", "--out", str(ref), *args], check=True,
                   capture_output=True)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "alfredmat", "preprocess", "--out", str(out), *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chunks = out / "valid_unseen" / ".chunks"
    deadline = time.time() + 120
    while time.time() < deadline and not (chunks.exists() and len(list(chunks.glob("*.json"))) >= 2):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(list(chunks.glob("*.json")))
    assert 2 <= done_before < 16 and not (out / "valid_unseen" / "manifest.json").exists()
    subprocess.run([sys.executable, "-m", "alfredmat", "preprocess", "--out", str(out), *args], check=True,
                   capture_output=True)
    ref_files = {p.name: p.read_bytes() for p in (ref / "valid_unseen").glob("*.parquet")}
    got_files = {p.name: p.read_bytes() for p in (out / "valid_unseen").glob("*.parquet")}
    assert ref_files == got_files and len(ref_files) == 3 * 16 + 1
    assert not list((out / "valid_unseen").glob(".*.tmp"))


def test_tests_split_has_no_subgoals(alfred_root, tmp_path):
    run(PreprocessConfig(str(alfred_root), str(tmp_path), ("tests_unseen",), workers=1, show_progress=False))
    m = Manifest.read(tmp_path / "tests_unseen")
    assert not m.has_plans and m.counts["subgoals"] == 0 and m.counts["annotations"] == 1529 and "no plans" in m.note
    assert m.counts["trajectories"] == 488


COMMANDS = (["preprocess"], ["train"], ["eval"], ["grid"], ["report"], ["synth"], ["demo"],
            ["bench", "preprocess"], ["bench", "train"], ["bench", "eval"], ["viz"])


def test_cli_help_for_every_command():
    from typer.testing import CliRunner

    from alfredmat.cli import app

    runner = CliRunner()
    top = runner.invoke(app, ["--help"])
    assert top.exit_code == 0
    for cmd in COMMANDS:
        r = runner.invoke(app, [*cmd, "--help"])
        assert r.exit_code == 0 and "Usage" in r.output and "Example" in r.output, cmd
