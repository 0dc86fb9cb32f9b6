"""`alfredmat synth`: generate rooms and episodes and write them as an ALFRED checkout.

Every random draw comes from a numpy Generator seeded by (seed, role, scene, episode), and every
file is written with sorted keys, so one seed always gives byte-identical files.
"""

from __future__ import annotations

import json
import shutil
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from alfredmat.alfred.vocab import PICKUPABLE, TASK_TYPES
from alfredmat.synth.config import SynthConfig  # defined there (torch-free); imported from here too
from alfredmat.synth.language import annotations
from alfredmat.synth.rooms import Room, generate_room
from alfredmat.synth.spec import AGENT_Y, KINDS
from alfredmat.synth.tasks import Episode, candidates, make_episode
from alfredmat.synth.world import PlanError

MARKER = "synth.json"
SPLITS = ("train", "valid_seen", "valid_unseen")


def scene_plan(cfg: SynthConfig) -> list[tuple[int, int, bool]]:
    """(scene index, scene_num, unseen) per scene: kinds cycle kitchen, living, bedroom, bathroom; the
    last quarter of the scenes (at least one when there are two or more) is held out as unseen."""
    n_unseen = max(1, round(cfg.scenes / 4)) if cfg.scenes >= 2 else 0
    return [(s, KINDS[s % 4].base + s // 4, s >= cfg.scenes - n_unseen) for s in range(cfg.scenes)]


def _names(rng: np.random.Generator, room: Room) -> dict[str, str]:
    """objectName `Type_hex8` per pickupable class of a scene (names repeat within a scene, as in ALFRED)."""
    classes = sorted(set(room.kind.pool) | {"Knife"})
    return {c: f"{c}_{int(rng.integers(2**32)):08x}" for c in classes}


def _choose_type(rng: np.random.Generator, room: Room, used: Counter, targets_per_kind: int) -> list[str]:
    """Feasible task types, the least generated so far first (ties in random order)."""
    feasible = [t for t in TASK_TYPES if candidates(room, t, False, targets_per_kind)]
    order = rng.permutation(len(feasible))
    return sorted((feasible[int(i)] for i in order), key=lambda t: used[t])


def _episode(rng: np.random.Generator, room: Room, used: Counter, sliced_turn: bool,
             names: dict[str, str], targets_per_kind: int = 0) -> Episode:
    """One episode of the least-used feasible task type (sliced when it is slicing's turn and possible)."""
    for tt in _choose_type(rng, room, used, targets_per_kind):
        for sliced in ((True, False) if sliced_turn else (False,)):
            specs = candidates(room, tt, sliced, targets_per_kind)
            for _ in range(12 if specs else 0):
                try:
                    return make_episode(rng, room, specs[int(rng.integers(len(specs)))], names)
                except PlanError:
                    continue
    raise RuntimeError(f"no episode could be generated in scene {room.scene_num}")


def _trial_id(rng: np.random.Generator) -> str:
    month, day, hour = int(rng.integers(5, 10)), int(rng.integers(1, 29)), int(rng.integers(24))
    minute, sec, us = int(rng.integers(60)), int(rng.integers(60)), int(rng.integers(10**6))
    return f"trial_T2019{month:02d}{day:02d}_{hour:02d}{minute:02d}{sec:02d}_{us:06d}"


def traj_data(ep: Episode, room: Room, trial: str, rng: np.random.Generator) -> dict[str, Any]:
    """The traj_data.json document of an episode (ALFRED json_2.1.0 schema)."""
    s = ep.spec
    params = {"mrecep_target": s.mrecep, "object_sliced": s.sliced, "object_target": s.obj,
              "parent_target": s.parent, "toggle_target": s.toggle}
    init = {"action": "TeleportFull", "horizon": ep.start.horizon, "rotateOnTeleport": True,
            "rotation": ep.start.rotation, "x": ep.start.x, "y": AGENT_Y, "z": ep.start.z}
    scene = {"dirty_and_empty": s.task_type == "pick_clean_then_place_in_recep",
             "floor_plan": f"FloorPlan{room.scene_num}", "init_action": init, "object_poses": ep.object_poses,
             "object_toggles": [{"isOn": False, "objectType": s.toggle}] if s.toggle else [],
             "random_seed": ep.random_seed, "scene_num": room.scene_num}
    images = [{"high_idx": a["high_idx"], "image_name": f"{k:09d}.png", "low_idx": k}
              for k, a in enumerate(ep.low)]
    anns = annotations(rng, {**params, "task_type": s.task_type}, ep.high, ep.low)
    return {"images": images, "pddl_params": params, "plan": {"high_pddl": ep.high, "low_actions": ep.low},
            "scene": scene, "task_id": trial, "task_type": s.task_type, "turk_annotations": {"anns": anns}}


def _dump(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=4, sort_keys=True) + "\n")


def write_layout(root: Path, room: Room) -> None:
    """gen/layouts/FloorPlan<N>-{layout.npy, objects.json, openable.json}."""
    base = root / "gen" / "layouts" / f"FloorPlan{room.scene_num}"
    base.parent.mkdir(parents=True, exist_ok=True)
    pts = np.array(sorted(room.reachable, key=lambda p: (p[1], p[0])), dtype=np.float64) * 0.25
    with open(f"{base}-layout.npy", "wb") as f:
        np.save(f, pts)
    classes = sorted(room.classes() | {c for c in room.kind.pool if c in PICKUPABLE} | {"Knife"})
    _dump(Path(f"{base}-objects.json"), classes)
    poses = {s.object_id: [s.pose.x, s.pose.z, s.pose.rotation, s.pose.horizon]
             for s in room.statics if s.receptacle}
    _dump(Path(f"{base}-openable.json"), poses)


def _prepare_root(root: Path) -> None:
    """Refuse to write over a non-synthetic checkout; clear an earlier synthetic one."""
    if (root / MARKER).exists():
        for sub in ("data", "gen"):
            shutil.rmtree(root / sub, ignore_errors=True)
    elif (root / "data").exists() or (root / "gen").exists():
        raise FileExistsError(f"{root} already holds data/ or gen/ not written by `alfredmat synth`")
    root.mkdir(parents=True, exist_ok=True)
    _dump(root / MARKER, {"state": "being written"})  # a killed run's root is ours to clear on the rerun


def run(cfg: SynthConfig) -> dict[str, Any]:
    """Generate the scenes and episodes of `cfg` under `cfg.out`; returns a summary."""
    t0 = time.perf_counter()
    root = Path(cfg.out)
    _prepare_root(root)
    splits: dict[str, list[dict[str, Any]]] = {k: [] for k in SPLITS + ("tests_seen", "tests_unseen")}
    used: Counter = Counter()
    n_valid_seen = max(1, cfg.episodes_per_scene // 5) if cfg.episodes_per_scene >= 2 else 0
    for s, scene_num, unseen in scene_plan(cfg):
        room_rng = np.random.default_rng([cfg.seed, 0, s])
        room = generate_room(room_rng, KINDS[s % 4], scene_num)
        names = _names(room_rng, room)
        write_layout(root, room)
        trials: set[str] = set()
        for e in range(cfg.episodes_per_scene):
            rng = np.random.default_rng([cfg.seed, 1, s, e])
            ep = _episode(rng, room, used, sum(used.values()) % 3 == 2, names, cfg.targets_per_kind)
            used[ep.spec.task_type] += 1
            trial = _trial_id(rng)
            while trial in trials:
                trial = _trial_id(rng)
            trials.add(trial)
            split = "valid_unseen" if unseen else ("valid_seen" if e >= cfg.episodes_per_scene - n_valid_seen
                                                   else "train")
            task = f"{ep.spec.folder(scene_num)}/{trial}"
            _dump(root / "data" / "json_2.1.0" / split / task / "traj_data.json", traj_data(ep, room, trial, rng))
            splits[split] += [{"repeat_idx": r, "task": task} for r in range(3)]
    _dump(root / "data" / "splits" / "oct21.json", splits)
    summary = {"config": {k: v for k, v in asdict(cfg).items() if k != "out"},
               "episodes": {k: len(v) for k, v in splits.items()},
               "trajectories": {k: len(v) // 3 for k, v in splits.items() if k in SPLITS},
               "task_types": dict(sorted(used.items()))}
    _dump(root / MARKER, summary)
    return {**summary, "seconds": round(time.perf_counter() - t0, 3)}
