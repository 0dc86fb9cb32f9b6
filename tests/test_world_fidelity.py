"""The world tells a controller nothing an agent in AI2-THOR would not know, and the training maps are
the test maps: the expert's replay at evaluation reproduces every shard row (real data)."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import fields
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from sim_helpers import oid, runner, tiny_world

from alfredmat.alfred.inventory import inventory_for
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import read_trajectory
from alfredmat.alfred.vocab import PICKUPABLE
from alfredmat.evaluate.job import EvalConfig, run
from alfredmat.sim.actions import interact
from alfredmat.sim.loop import run_episode
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Observation
from alfredmat.sim.setup import episode_world, expert_cells
from alfredmat.sim.state import WorldObject, cell_of

SPLITS = {"seen": "valid_seen", "unseen": "valid_unseen"}


def _table(directory: Path, name: str) -> list[dict]:
    files = sorted(directory.glob(f"{name}-*.parquet"))
    return pa.concat_tables([pq.read_table(f) for f in files]).to_pylist()


@pytest.fixture(scope="module")
def replays(alfred_root: Path, valid_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The expert's own steps replayed by `alfredmat eval`, maps and final states dumped, with the furniture
    inventory the shards were made with (the root may have gained the train split since)."""
    out = {}
    for split, name in SPLITS.items():
        d = tmp_path_factory.mktemp(f"replay-{split}")
        res = run(EvalConfig(str(alfred_root), split, str(d), expert_nav="replay", dump_observations=True,
                             dump_states=True, shards=str(valid_shards / name)))
        a = res["results"]["all"]
        assert a["success"]["success_rate"] == 1.0 and a["goal_condition_success"]["goal_condition_success_rate"] == 1.0
        out[split] = d
    return out


def test_eval_maps_equal_the_shard_rows(valid_shards: Path, replays: dict[str, Path]) -> None:
    """Every subgoal's map, floor and held class at evaluation equal its training row, for every row."""
    for split, name in SPLITS.items():
        rows = {(r["task_id"], r["subgoal_index"]): r for r in _table(valid_shards / name, "subgoals")}
        covered, lines, mismatched = set(), 0, []
        for f in sorted((replays[split] / "observations").glob("*.jsonl")):
            task_id = f.stem.rsplit("_", 1)[0]
            for line in f.read_text().splitlines():
                o = json.loads(line)
                key = (task_id, o["subgoal_index"])
                r, lines = rows[key], lines + 1
                covered.add(key)
                if any(list(r[c]) != o[c] for c in ("state_voxels", "state_classes", "state_floor")) \
                        or r["held_class"] != o["held_class"]:
                    mismatched.append(key)
        print(f"{name}: {lines} dumped maps of {len(covered)} shard rows, {len(mismatched)} differ")
        assert covered == set(rows) and not mismatched, mismatched[:5]


def test_every_trajectory_of_a_floor_plan_has_the_same_furniture(valid_shards: Path,
                                                                 replays: dict[str, Path]) -> None:
    """A Faucet (say) is on the map of every episode of its floor plan, not only in clean tasks."""
    checked = 0
    for split, name in SPLITS.items():
        scene_of = {r["task_id"]: r["scene_num"] for r in _table(valid_shards / name, "trajectories")}
        furniture: dict[int, dict[str, frozenset[str]]] = defaultdict(dict)
        for f in (replays[split] / "states").glob("*.json"):
            d = json.loads(f.read_text())
            ids = frozenset(o["objectId"] for o in d["metadata"]["objects"] if o["objectType"] not in PICKUPABLE)
            furniture[scene_of[d["task_id"]]][d["task_id"]] = ids
        for scene, by_task in furniture.items():
            if len(by_task) >= 2:
                assert len(set(by_task.values())) == 1, (name, scene)
                checked += 1
    assert checked >= 60  # 66 floor plans have two or more valid trajectories (measured)


def test_no_sliced_piece_before_its_slice(valid_shards: Path) -> None:
    names = json.loads((valid_shards / "valid_seen" / "manifest.json").read_text())["argument_classes"]
    rows_checked = 0
    for name in SPLITS.values():
        by_task = defaultdict(list)
        for r in _table(valid_shards / name, "subgoals"):
            by_task[r["task_id"]].append(r)
        for rows in by_task.values():
            rows.sort(key=lambda r: r["subgoal_index"])
            slices = [i for i, r in enumerate(rows) if r["action"] == "SliceObject"]
            for r in rows[: slices[0] + 1] if slices else []:
                rows_checked += 1
                assert not any(names[c].endswith("Sliced") for c in r["state_classes"]), r["task_id"]
    assert rows_checked > 100


def test_the_ground_channel_is_the_floor_seen(valid_shards: Path, alfred_root: Path) -> None:
    """Not the whole floor from step 0: the observed floor grows within an episode from a part of it."""
    ar = AlfredRoot.find(alfred_root)
    scene_of = {r["task_id"]: r["scene_num"] for r in _table(valid_shards / "valid_unseen", "trajectories")}
    by_task = defaultdict(list)
    for r in _table(valid_shards / "valid_unseen", "subgoals"):
        by_task[r["task_id"]].append(r)
    partial = 0
    for task_id, rows in by_task.items():
        rows.sort(key=lambda r: r["subgoal_index"])
        lay = load_layout(str(ar.layouts), scene_of[task_id])
        whole = set(lay.grid.flat_cells_2d(lay.reachable).tolist())
        floors = [set(r["state_floor"]) for r in rows]
        assert all(a <= b for a, b in zip(floors, floors[1:])), task_id
        partial += len(floors[0] - whole) <= 8 and len(floors[0]) < len(whole)
    assert partial >= 0.95 * len(by_task)


def test_policies_get_the_instruction_only() -> None:
    assert {f.name for f in fields(EpisodeContext)} == {"task_id", "repeat_idx", "goal"}


class _StopAtOnce:
    observes = True

    def __init__(self) -> None:
        self.seen_at: tuple[int, int] | None = None
        self.runner = None

    def reset(self, ctx: EpisodeContext) -> None:
        pass

    def next_subgoal(self, obs: Observation):
        self.seen_at = (self.runner.steps, obs.pose.rotation)
        return STOP_SUBGOAL


def test_an_observing_episode_starts_with_the_counted_spin() -> None:
    r = runner(observe=True)
    policy = _StopAtOnce()
    policy.runner = r
    run_episode(r, policy, EpisodeContext("t", 0, ""))
    assert policy.seen_at == (4, 0) and r.steps == 4


def test_model_navigation_borrows_no_expert_cells(alfred_root: Path) -> None:
    ar = AlfredRoot.find(alfred_root)
    inventory = inventory_for(alfred_root)
    borrowed = 0
    for task in list(group_by_task(ar.episodes("valid_unseen")))[:60]:
        traj = read_trajectory(ar.traj_path("valid_unseen", task))
        layout = load_layout(str(ar.layouts), traj.scene_num)
        static = inventory.static_ids(traj.scene_num)
        world = episode_world(traj, layout, static)
        lattice = {cell_of(x, z) for x, z in layout.reachable}
        assert cell_of(traj.init_pose.x, traj.init_pose.z) in world.reachable
        assert world.reachable == world.floor
        extra = world.reachable - lattice
        assert len(extra) <= 8  # the start cell and its join, nothing of the route
        off_layout = expert_cells(traj) - world.reachable
        borrowed += bool(off_layout)
        assert expert_cells(traj) <= episode_world(traj, layout, static, expert_path=True).reachable
    assert borrowed > 0  # the expert does walk where gen/layouts has no cell


def test_expert_with_the_worlds_own_navigation(alfred_root: Path, tmp_path: Path) -> None:
    """No borrowed cells: unseen all solved; seen's few failures are cells gen/layouts lacks."""
    for split, floor in (("unseen", 1.0), ("seen", 0.98)):
        res = run(EvalConfig(str(alfred_root), split, str(tmp_path / split), expert_nav="computed"))
        a = res["results"]["all"]
        print(split, a["success"], [f["trial"] for f in res["failures"]])
        assert a["success"]["success_rate"] >= floor
        assert "path_length_weighted_goal_condition_success_rate" in a  # ALFRED's key name
        for line in (tmp_path / split / "episodes.jsonl").read_text().splitlines():
            rec = json.loads(line)
            # the first failure is a cell gen/layouts lacks; later ones follow from it (hands still full)
            assert rec["success"] or "no path to an interaction pose" in rec["failed_subgoals"][0], rec


def test_faucet_cleans_the_closest_visible_basin() -> None:
    w = tiny_world()
    hidden = WorldObject("Sink|+01.30|+01.00|+01.85|SinkBasin", "SinkBasin", (1.3, 1.0, 1.85))
    w.objects[hidden.object_id] = hidden
    w.attach(hidden.object_id, oid(w, "Fridge"))  # closer to the faucet, but inside the closed fridge
    w.attach(oid(w, "Mug"), hidden.object_id)
    basin = "Sink|+01.30|+00.80|+01.60|SinkBasin"
    assert interact(w, "PickupObject", oid(w, "Apple")) is None
    assert interact(w, "PutObject", basin) is None
    assert interact(w, "ToggleObjectOn", oid(w, "Faucet")) is None
    assert w.cleaned == {oid(w, "Apple")}


def test_microwave_heats_the_scenes_first_microwave() -> None:
    w = tiny_world()
    first = WorldObject("Microwave|+00.00|+00.90|+01.90", "Microwave", (0.0, 0.9, 1.9))
    w.objects[first.object_id] = first
    w.attach(oid(w, "Knife"), first.object_id)
    second = "Microwave|+01.40|+00.90|+01.90"
    assert interact(w, "ToggleObjectOn", second) is None
    assert w.heated == {oid(w, "Knife")}


def test_an_empty_fridge_keeps_the_cooled_set() -> None:
    """THOR reports [] for an empty receptacle, so ALFRED's `else set()` branch never clears the set."""
    w = tiny_world()
    fridge = oid(w, "Fridge")
    w.cooled.add("Apple|earlier")
    w.detach(oid(w, "Mug"))
    assert interact(w, "OpenObject", fridge) is None and interact(w, "CloseObject", fridge) is None
    assert w.cooled == {"Apple|earlier"}


def test_start_cells_that_gen_layouts_misses(alfred_root: Path) -> None:
    """The figures behind the start-cell join (evaluation.md): missing in 84 of 506 valid trajectories,
    never more than 7 cells from the lattice; the join puts every start on the world's floor."""
    ar = AlfredRoot.find(alfred_root)
    inventory = inventory_for(alfred_root)
    missing, far = 0, []
    total = 0
    for split in SPLITS.values():
        for task in group_by_task(ar.episodes(split)):
            traj = read_trajectory(ar.traj_path(split, task))
            layout = load_layout(str(ar.layouts), traj.scene_num)
            lattice = {cell_of(x, z) for x, z in layout.reachable}
            s = cell_of(traj.init_pose.x, traj.init_pose.z)
            total += 1
            if s not in lattice:
                missing += 1
                far.append(min(abs(a - s[0]) + abs(b - s[1]) for a, b in lattice))
                world = episode_world(traj, layout, inventory.static_ids(traj.scene_num))
                assert s in world.floor and len(world.floor - lattice) == far[-1], task
    print(f"start cell missing from gen/layouts: {missing} of {total}; distance {sorted(far)[-5:]} (largest)")
    assert total == 506 and missing == 84 and max(far) <= 7
