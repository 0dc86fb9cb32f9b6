"""What an evaluation reads besides the ALFRED root: the split's shards (teacher-forced F1) and the
static-object inventory, found next to the run's training shards unless stated (--shards,
--inventory), and checked against the root being evaluated.

A run trained on one root and evaluated on another would otherwise silently score its F1 on the
training root's shards and place the training root's furniture in the evaluated scenes. A found input
that does not match the evaluated root is an error; a stated one is used as stated (with a warning
when it does not match) and recorded in results.json's `inputs`."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from alfredmat.alfred.inventory import INVENTORY_FILE, Inventory, inventory_for
from alfredmat.alfred.splits import AlfredRoot, Episode
from alfredmat.sim import WORLD_VERSION
from alfredmat.util.errors import UnreadableFileError, read_toml
from alfredmat.util.log import get_logger

if TYPE_CHECKING:
    from alfredmat.evaluate.config import EvalConfig

log = get_logger(__name__)


class InputMismatchError(ValueError):
    """Shards or an inventory found next to the run that belong to another ALFRED root."""


@dataclass
class Inputs:
    """The resolved inputs and their record (results.json `inputs`)."""

    shards: Path | None
    inventory: Inventory
    record: dict[str, Any] = field(default_factory=dict)


def run_config(cfg: EvalConfig) -> dict[str, Any]:
    """The training run's config.toml ({} without a run); UnreadableFileError naming it when damaged."""
    path = Path(cfg.run or "") / "config.toml"
    return read_toml(path) if cfg.run and path.is_file() else {}


def training_shards(cfg: EvalConfig) -> Path | None:
    """The run's training shard directory (config.toml [data] shards)."""
    train_dir = run_config(cfg).get("data", {}).get("shards", "")
    return Path(train_dir) if train_dir else None


def shards_for(cfg: EvalConfig) -> Path | None:
    """The split's shard directory: --shards, else the sibling of the run's training shards."""
    if cfg.shards:
        return Path(cfg.shards)
    train_dir = training_shards(cfg)
    cand = train_dir.parent / cfg.split if train_dir is not None else None
    return cand if cand is not None and (cand / "manifest.json").is_file() else None


def shards_inventory(cfg: EvalConfig) -> str | None:
    """The inventory the run's shards were made with (SHARDS/inventory.json), so that a model meets the
    furniture it was trained with even if the root has changed since (say, train unpacked later)."""
    shards = shards_for(cfg)
    cand = shards.parent / INVENTORY_FILE if shards is not None else None
    return str(cand) if cand is not None and cand.is_file() else None


def _shard_trials(shards: Path) -> tuple[set[str], str, int]:
    """The trial ids a shard directory holds, the root its manifest names and the world it was replayed in."""
    import pyarrow.parquet as pq

    from alfredmat.preprocess.manifest import MANIFEST_FILE, Manifest

    m = Manifest.read(shards)  # a ManifestError (an UnreadableFileError) naming it when damaged
    try:
        files = [shards / str(e["file"]) for e in m.shards["trajectories"]]
    except (KeyError, TypeError) as e:
        raise UnreadableFileError(shards / MANIFEST_FILE, f"not a shard manifest (no trajectory shards: {e})") from None
    trials: set[str] = set()
    for f in files:
        try:
            trials |= set(pq.read_table(f, columns=["task_id"]).column("task_id").to_pylist())
        except (OSError, ValueError, KeyError) as e:  # pyarrow's errors are OSError / ValueError subclasses
            raise UnreadableFileError(f, f"unreadable Parquet file ({str(e).splitlines()[0]}); re-run "
                                         "`alfredmat preprocess`") from None
    return trials, str(m.source_root), m.world_version


def training_world(cfg: EvalConfig) -> int | None:
    """The world version of the run's training shards (their manifest; 1 when it has none), None without them."""
    from alfredmat.preprocess.manifest import MANIFEST_FILE, Manifest

    train_dir = training_shards(cfg)
    if train_dir is None or not (train_dir / MANIFEST_FILE).is_file():
        return None
    return Manifest.read(train_dir).world_version


def _scene(ar: AlfredRoot, ep: Episode) -> int | None:
    """An episode's floor plan: ALFRED's task folders end in it (…-Shelf-301); else the trajectory's."""
    tail = ep.task.split("/")[0].rsplit("-", 1)[-1]
    if tail.isdigit():
        return int(tail)
    from alfredmat.alfred.trajectory import TrajectoryError, read_trajectory

    try:
        return read_trajectory(ar.traj_path(ep.split, ep.task)).scene_num
    except TrajectoryError:
        return None  # reported (as an `error` record) when the episode runs


def foreign_ids(inventory: Inventory, ar: AlfredRoot, scenes: set[int]) -> tuple[int, int]:
    """(absent, checked): of the inventory's objects in `scenes` whose type the root's layouts list
    (gen/layouts/FloorPlanN-openable.json), how many the layouts do not name. The same root's inventory
    misses a few (ALFRED's files do not list every receptacle: 40 of 908 on the real data), another
    root's nearly all (the same floor plan numbers, other furniture)."""
    absent = checked = 0
    for scene in sorted(scenes):
        f = ar.layouts / f"FloorPlan{scene}-openable.json"
        try:
            named = set(json.loads(f.read_text()))
        except (OSError, ValueError):
            continue
        types = {k.split("|")[0] for k in named}
        for oid in inventory.static_ids(scene):
            if oid.split("|")[0] in types:
                checked += 1
                absent += oid not in named
    return absent, checked


def resolve_inputs(cfg: EvalConfig, ar: AlfredRoot, episodes: list[Episode], with_shards: bool = True) -> Inputs:
    """The shards (policy model; `with_shards`) and inventory this evaluation uses, checked against the
    evaluated root. Runs before anything is written, so that a mismatch or a damaged run config leaves
    no directory. `alfredmat viz` takes the same inventory (without the shards: it scores no F1)."""
    record: dict[str, Any] = {}
    problems: list[tuple[str, bool]] = []  # (what does not match, whether the user stated that input)
    shards = shards_for(cfg) if cfg.policy == "model" and with_shards else None
    if shards is not None:
        trials, source, world = _shard_trials(shards)
        ours = {e.task.split("/")[-1] for e in episodes}
        foreign = trials - {e.task.split("/")[-1] for e in ar.episodes(cfg.split)}
        record["shards"] = {"path": str(shards), "source_root": source, "stated": bool(cfg.shards),
                            "trials": len(trials), "trials_evaluated": len(trials & ours),
                            "trials_not_in_root": len(foreign)}
        if foreign:
            problems.append((f"the {cfg.split} shards {shards} (made from {source}) hold {len(foreign)} of "
                             f"{len(trials)} trials that {ar.root}'s {cfg.split} does not have; pass --shards DIR "
                             "(this root's shards)", bool(cfg.shards)))
        if world != WORLD_VERSION:
            why = (f"{shards}/manifest.json: replayed in world version {world}, this alfredmat's world is version "
                   f"{WORLD_VERSION}, so the F1 would be scored on maps no episode sees")
            if not cfg.shards:
                raise InputMismatchError(f"{why}; re-run `alfredmat preprocess` (or pass --shards DIR)")
            log.warning(f"alfredmat: {why}: used as stated")
    trained_in = training_world(cfg) if cfg.policy == "model" else None
    record["world"] = {"version": WORLD_VERSION, "eval_shards": world if shards is not None else None,
                       "training_shards": trained_in}
    if trained_in is not None and trained_in != WORLD_VERSION:
        log.warning(f"alfredmat: {training_shards(cfg)}: the run was trained on maps of world version {trained_in}, "
                    f"evaluated in world version {WORLD_VERSION} (recorded in results.json's inputs.world)")
    inv_path = cfg.inventory or shards_inventory(cfg)
    inventory = inventory_for(ar.root, inv_path)
    scenes = {s for s in (_scene(ar, e) for e in episodes) if s is not None}
    missing = sorted(scenes - set(inventory.scenes))
    absent, checked = foreign_ids(inventory, ar, scenes)
    record["inventory"] = {"path": inv_path or "the root's own (cached)", "digest": inventory.digest(),
                           "source_root": inventory.provenance.get("source", "?"), "stated": bool(cfg.inventory),
                           "scenes_missing": missing, "objects_not_in_layouts": [absent, checked]}
    if inv_path and checked and absent > checked / 2:
        problems.append((f"the inventory {inv_path} (built from {inventory.provenance.get('source', '?')}) names "
                         f"{absent} of {checked} objects that this root's layouts do not have in the evaluated "
                         "scenes; pass --inventory FILE (this root's)", bool(cfg.inventory)))
    elif inv_path and missing:
        problems.append((f"the inventory {inv_path} (built from {inventory.provenance.get('source', '?')}) has no "
                         f"static objects for {len(missing)} of the {len(scenes)} evaluated scenes (e.g. "
                         f"{', '.join(map(str, missing[:4]))}); pass --inventory FILE (this root's)",
                         bool(cfg.inventory)))
    for p, _ in (x for x in problems if x[1]):
        log.warning(f"alfredmat: {p.split('; pass --')[0]}: used as stated")
    errors = [p for p, stated in problems if not stated]
    if errors:
        raise InputMismatchError(f"evaluating {ar.root} with another root's inputs: {'; '.join(errors)}")
    return Inputs(shards, inventory, record)
