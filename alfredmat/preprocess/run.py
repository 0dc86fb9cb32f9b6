"""`alfredmat preprocess`: every split's trajectories → Parquet shards, in parallel and resumable.

    alfredmat preprocess --alfred-root ~/alfred --out shards --splits train,valid_seen,valid_unseen

Trajectories are cut into fixed chunks in split order; each chunk's shards are written atomically
and then recorded in a chunk record, so a rerun after an interruption skips finished chunks and ends
with byte-for-byte the same tables. The manifest is written last.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from alfredmat.alfred.inventory import INVENTORY_FILE, Inventory, inventory_for
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import TrajectoryError
from alfredmat.preprocess.config import PreprocessConfig  # defined there (torch-free); imported from here too
from alfredmat.preprocess.manifest import Manifest
from alfredmat.preprocess.schema import SCHEMAS, TABLES, shard_name
from alfredmat.preprocess.worker import TaskJob, TaskResult, process_task
from alfredmat.sim import WORLD_VERSION
from alfredmat.util.errors import read_json
from alfredmat.util.io import atomic_path, atomic_write_text
from alfredmat.util.log import get_logger
from alfredmat.util.progress import progress_bar

log = get_logger(__name__)

CHUNK_DIR = ".chunks"


@dataclass
class SplitReport:
    """What one split produced."""

    split: str
    counts: dict[str, int]
    rejected: list[dict]
    seconds: float = 0.0


def run(cfg: PreprocessConfig) -> list[SplitReport]:
    """Preprocess every requested split; returns per-split counts and rejects.

    The floor plans' furniture comes from one inventory (alfred/inventory.py), written to
    `<out>/inventory.json` first; evaluation uses the same table."""
    root = AlfredRoot.find(cfg.alfred_root)
    inv = inventory_for(root.root, cfg.inventory)
    inv_path = Path(cfg.out) / INVENTORY_FILE
    if not inv_path.is_file() or Inventory.load(inv_path).digest() != inv.digest():
        inv.save(inv_path)
    return [_run_split(cfg, root, split, inv_path, inv.digest()) for split in cfg.splits]


def _chunks(cfg: PreprocessConfig, root: AlfredRoot, split: str, inventory: Path) -> list[list[TaskJob]]:
    tasks = group_by_task(root.episodes(split))
    jobs = [TaskJob(str(root.root), split, t, tuple(r), str(inventory), cfg.noisy, cfg.perception_seed)
            for t, r in tasks.items()]
    return [jobs[i:i + cfg.chunk_size] for i in range(0, len(jobs), cfg.chunk_size)]


def _run_split(cfg: PreprocessConfig, root: AlfredRoot, split: str, inventory: Path, digest: str) -> SplitReport:
    import time

    t0 = time.perf_counter()
    out = Path(cfg.out) / split
    (out / CHUNK_DIR).mkdir(parents=True, exist_ok=True)
    chunks = _chunks(cfg, root, split, inventory)
    perception = cfg.perception_record()
    pending = [i for i in range(len(chunks)) if not _chunk_done(out, i, digest, perception)]
    total = sum(len(chunks[i]) for i in pending)
    with progress_bar(f"preprocess {split}", total, "traj", enabled=cfg.show_progress) as advance:
        for index, results in _process(cfg, [(i, chunks[i]) for i in pending]):
            _write_chunk(out, index, results, digest, perception)
            advance(len(results))
    records = [_read_record(out, i) for i in range(len(chunks))]
    manifest = _manifest(cfg, root, split, out, records)
    manifest.inventory = {"file": str(inventory.resolve()), "digest": digest,
                          **Inventory.load(inventory).provenance}
    manifest.perception = perception or {}
    manifest.write(out)
    return SplitReport(split, manifest.counts, manifest.rejected, time.perf_counter() - t0)


def _process(cfg: PreprocessConfig, work: list[tuple[int, list[TaskJob]]]) -> Iterator[tuple[int, list[TaskResult]]]:
    """Results chunk by chunk, in order; jobs are spread over a process pool."""
    flat = [job for _, jobs in work for job in jobs]
    if not flat:
        return
    if cfg.workers == 1:
        stream: Iterable[TaskResult] = map(process_task, flat)
        yield from _regroup(work, stream)
        return
    with mp.get_context("fork").Pool(cfg.workers) as pool:
        yield from _regroup(work, pool.imap(process_task, flat, chunksize=4))


def _regroup(work: list[tuple[int, list[TaskJob]]], stream: Iterable[TaskResult]) -> Iterator[tuple[int, list[TaskResult]]]:
    it = iter(stream)
    for index, jobs in work:
        results = []
        for _ in jobs:
            res = next(it)
            for r in res.rejects:
                log.warning(f"alfredmat: rejected {r['path']}: {r['reason']}")
            results.append(res)
        yield index, results


def _record_path(out: Path, index: int) -> Path:
    return out / CHUNK_DIR / f"chunk-{index:05d}.json"


def _chunk_done(out: Path, index: int, digest: str, perception: dict | None) -> bool:
    """A chunk is done when its record exists, was made with this inventory, perception and world (a chunk of
    an older world, whose record has no number, is redone), and every shard it lists is a readable Parquet file."""
    try:
        rec = _read_record(out, index)
        if (rec.get("inventory") != digest or rec.get("perception") != perception
                or rec.get("world_version", 1) != WORLD_VERSION):
            return False
        for name in rec["files"].values():
            pq.read_metadata(out / name)
        return True
    except (OSError, ValueError, KeyError, pa.ArrowException):
        return False


def _read_record(out: Path, index: int) -> dict:
    """A chunk's record through the run files' JSON reader (a torn one is an UnreadableFileError, a ValueError:
    the chunk is redone)."""
    return read_json(_record_path(out, index))


def _write_chunk(out: Path, index: int, results: list[TaskResult], digest: str, perception: dict | None) -> None:
    rows = {
        "trajectories": [r.trajectory for r in results if r.trajectory is not None],
        "annotations": [a for r in results for a in r.annotations],
        "subgoals": [s for r in results for s in r.subgoals],
    }
    files, counts = {}, {}
    for table in TABLES:
        counts[table] = len(rows[table])
        if rows[table]:
            files[table] = shard_name(table, index)
            write_table(out / files[table], table, rows[table])
    record = {"index": index, "inventory": digest, "world_version": WORLD_VERSION, "files": files, "counts": counts,
              "rejected": [x for r in results for x in r.rejects],
              "scenes": sorted({r.scene_num for r in results if r.scene_num is not None and r.trajectory})}
    if perception is not None:
        record["perception"] = perception
    atomic_write_text(_record_path(out, index), json.dumps(record, indent=1) + "\n")


def write_table(path: Path, table: str, rows: list[dict]) -> None:
    """Write rows as one Parquet shard with the table's schema, atomically."""
    schema = SCHEMAS[table]
    cols = {f.name: [r[f.name] for r in rows] for f in schema}
    tbl = pa.Table.from_pydict(cols, schema=schema)
    with atomic_path(path) as tmp:
        pq.write_table(tbl, tmp, compression="zstd")


def _scenes_table(root: AlfredRoot, out: Path, scene_nums: list[int]) -> str | None:
    rows = []
    for n in scene_nums:
        try:
            lay = load_layout(str(root.layouts), n)
        except TrajectoryError:
            continue
        cells = np.unique(lay.grid.flat_cells_2d(lay.reachable))
        rows.append({"scene_num": n, "grid_origin_x": lay.grid.x0, "grid_origin_z": lay.grid.z0,
                     "reachable_cells": cells[cells >= 0].astype(np.int32)})
    if not rows:
        return None
    name = shard_name("scenes", 0)
    write_table(out / name, "scenes", rows)
    return name


def _manifest(cfg: PreprocessConfig, root: AlfredRoot, split: str, out: Path, records: list[dict]) -> Manifest:
    has_plans = not split.startswith("tests")
    scenes = sorted({s for r in records for s in r["scenes"]}) if has_plans else []
    scene_file = _scenes_table(root, out, scenes)
    shards: dict[str, list[dict]] = {t: [] for t in TABLES}
    for r in records:
        for table, name in r["files"].items():
            shards[table].append({"file": name, "rows": r["counts"][table]})
    if scene_file:
        shards["scenes"] = [{"file": scene_file, "rows": len(scenes)}]
    counts = {t: sum(r["counts"][t] for r in records) for t in TABLES}
    counts["scenes"] = len(scenes)
    note = "" if has_plans else "test split: no plans, so trajectories and annotations only (no subgoals)"
    skip = ("show_progress", "workers") + (("perception", "perception_seed") if cfg.noisy is None else ())
    conf = {k: v for k, v in asdict(cfg).items() if k not in skip}
    return Manifest(split=split, source_root=str(root.root), has_plans=has_plans, counts=counts, shards=shards,
                    rejected=[x for r in records for x in r["rejected"]], config=conf, note=note)
