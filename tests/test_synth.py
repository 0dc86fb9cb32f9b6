"""`alfredmat synth`: the generated mini-ALFRED must be a faithful, valid, deterministic ALFRED checkout.

Checks: byte-identical output per seed; the real files' key structure; dead-reckoned GotoLocation
poses equal their `loc`; every navigation step stays on the lattice; interaction masks contain the
projected target; all task types (and sliced variants) appear; unseen scenes are disjoint from train;
every trajectory preprocesses without a reject and the expert replays with SR = 100% in the
symbolic world. A hypothesis property runs the structural, preprocessing and replay checks over seeds.
"""

from __future__ import annotations

import glob
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from alfredmat.alfred.geometry import Camera, Pose, dead_reckon, step_pose
from alfredmat.alfred.masks import decode_rle
from alfredmat.alfred.trajectory import parse_object_id, read_trajectory
from alfredmat.alfred.vocab import NAVIGATION_ACTIONS, TASK_TYPES
from alfredmat.cli import app
from alfredmat.synth import SynthConfig, run

SPLITS = ("train", "valid_seen", "valid_unseen")


def _generate(root: Path, scenes: int = 8, episodes: int = 6, seed: int = 0) -> Path:
    run(SynthConfig(root, scenes, episodes, seed))
    return root


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default configuration (8 scenes × 6 episodes, seed 0), generated once."""
    return _generate(tmp_path_factory.mktemp("synth") / "root")


def _trajs(root: Path) -> list[tuple[str, dict[str, Any]]]:
    files = sorted(glob.glob(str(root / "data" / "json_2.1.0" / "*" / "*" / "*" / "traj_data.json")))
    return [(f, json.loads(Path(f).read_text())) for f in files]


def _layout(root: Path, scene_num: int) -> np.ndarray:
    return np.load(root / "gen" / "layouts" / f"FloorPlan{scene_num}-layout.npy")


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# --- determinism ---------------------------------------------------------------------------------
def test_same_seed_gives_identical_bytes(synth_root: Path, tmp_path: Path) -> None:
    again = _tree_bytes(_generate(tmp_path / "again"))
    assert again == _tree_bytes(synth_root)
    other = _tree_bytes(_generate(tmp_path / "other", scenes=2, episodes=2, seed=1))
    small = _tree_bytes(_generate(tmp_path / "small", scenes=2, episodes=2, seed=0))
    assert other != small


def test_rerun_replaces_earlier_output_and_refuses_foreign_roots(tmp_path: Path) -> None:
    root = _generate(tmp_path / "r", scenes=2, episodes=2, seed=3)
    first = _tree_bytes(root)
    _generate(root, scenes=2, episodes=2, seed=3)
    assert _tree_bytes(root) == first
    (tmp_path / "real" / "data").mkdir(parents=True)
    with pytest.raises(FileExistsError):
        _generate(tmp_path / "real", scenes=2, episodes=2)


# --- schema ----------------------------------------------------------------------------------------
TOP_KEYS = {"images", "pddl_params", "plan", "scene", "task_id", "task_type", "turk_annotations"}
SCENE_KEYS = {"dirty_and_empty", "floor_plan", "init_action", "object_poses", "object_toggles",
              "random_seed", "scene_num"}
INIT_KEYS = {"action", "horizon", "rotateOnTeleport", "rotation", "x", "y", "z"}
PDDL_KEYS = {"mrecep_target", "object_sliced", "object_target", "parent_target", "toggle_target"}
ANN_KEYS = {"assignment_id", "high_descs", "task_desc", "votes"}


def key_shapes(d: dict[str, Any]) -> dict[str, set[tuple[str, ...]]]:
    """The key sets of a traj_data.json, per section and per action kind."""
    out: dict[str, set[tuple[str, ...]]] = defaultdict(set)
    out["top"].add(tuple(sorted(d)))
    out["scene"].add(tuple(sorted(d["scene"])))
    out["init"].add(tuple(sorted(d["scene"]["init_action"])))
    out["pddl"].add(tuple(sorted(d["pddl_params"])))
    out["images"] |= {tuple(sorted(i)) for i in d["images"]}
    out["poses"] |= {tuple(sorted(p)) for p in d["scene"]["object_poses"]}
    out["anns"] |= {tuple(sorted(a)) for a in d["turk_annotations"]["anns"]}
    for h in d["plan"]["high_pddl"]:
        out["high"].add(tuple(sorted(h)))
        out["planner:" + h["planner_action"]["action"]].add(tuple(sorted(h["planner_action"])))
    for la in d["plan"]["low_actions"]:
        out["low"].add(tuple(sorted(la)))
        out["api:" + la["api_action"]["action"]].add(tuple(sorted(la["api_action"])))
        out["args:" + la["discrete_action"]["action"]].add(tuple(sorted(la["discrete_action"]["args"])))
    return out


def test_schema_matches_the_documented_keys(synth_root: Path) -> None:
    for path, d in _trajs(synth_root):
        assert set(d) == TOP_KEYS and set(d["scene"]) == SCENE_KEYS, path
        assert set(d["scene"]["init_action"]) == INIT_KEYS and set(d["pddl_params"]) == PDDL_KEYS
        init = d["scene"]["init_action"]
        assert init["action"] == "TeleportFull" and init["horizon"] == 30 and init["rotation"] % 90 == 0
        assert abs(init["y"] - 0.9009) < 0.01 and (round(init["x"] / 0.25) * 0.25 == init["x"])
        anns = d["turk_annotations"]["anns"]
        n_steps = sum(h["discrete_action"]["action"] != "NoOp" for h in d["plan"]["high_pddl"])
        assert len(anns) == 3 and all(set(a) == ANN_KEYS and len(a["high_descs"]) == n_steps for a in anns)
        assert d["plan"]["high_pddl"][-1]["planner_action"] == {"action": "End", "value": 1}
        assert [h["high_idx"] for h in d["plan"]["high_pddl"]] == list(range(len(d["plan"]["high_pddl"])))
        assert Path(path).parent.name == d["task_id"]
        for p in d["scene"]["object_poses"]:
            cls, hex8 = p["objectName"].rsplit("_", 1)
            assert len(hex8) == 8 and int(hex8, 16) >= 0 and cls


def test_schema_matches_real_alfred_files(synth_root: Path, alfred_root: Path) -> None:
    real: dict[str, set[tuple[str, ...]]] = defaultdict(set)
    files = sorted(glob.glob(str(alfred_root / "data" / "json_2.1.0" / "valid_seen" / "*" / "*" / "traj_data.json")))
    for f in files[::3]:
        for k, v in key_shapes(json.loads(Path(f).read_text())).items():
            real[k] |= v
    mine: dict[str, set[tuple[str, ...]]] = defaultdict(set)
    for _, d in _trajs(synth_root):
        for k, v in key_shapes(d).items():
            mine[k] |= v
    for k, v in mine.items():
        assert v <= real[k], (k, v - real[k])


def test_splits_file_and_layouts(synth_root: Path) -> None:
    splits = json.loads((synth_root / "data" / "splits" / "oct21.json").read_text())
    assert set(splits) == set(SPLITS) | {"tests_seen", "tests_unseen"}
    assert splits["tests_seen"] == [] and splits["tests_unseen"] == []
    for split in SPLITS:
        for e in splits[split]:
            assert (synth_root / "data" / "json_2.1.0" / split / e["task"] / "traj_data.json").exists()
            assert e["repeat_idx"] in (0, 1, 2)
    for npy in (synth_root / "gen" / "layouts").glob("*-layout.npy"):
        pts = np.load(npy)
        assert pts.ndim == 2 and pts.shape[1] == 2 and pts.dtype == np.float64
        assert np.allclose(pts / 0.25, np.round(pts / 0.25))
        stem = str(npy)[: -len("-layout.npy")]
        classes = json.loads(Path(stem + "-objects.json").read_text())
        openable = json.loads(Path(stem + "-openable.json").read_text())
        assert isinstance(classes, list) and classes
        for oid, (x, z, rot, hor) in openable.items():
            assert parse_object_id(oid).object_type in classes
            assert rot % 90 == 0 and hor % 15 == 0 and (x, z) in {tuple(p) for p in pts}


# --- geometry: navigation, poses, masks ------------------------------------------------------------
def check_navigation(root: Path, d: dict[str, Any]) -> None:
    """Goto poses equal their loc, every step is on the lattice, every pose's horizon within THOR's."""
    lattice = {(round(x / 0.25), round(z / 0.25)) for x, z in _layout(root, d["scene"]["scene_num"])}
    init = d["scene"]["init_action"]
    low = d["plan"]["low_actions"]
    poses = dead_reckon(Pose(init["x"], init["z"], init["rotation"], init["horizon"]),
                        [a["discrete_action"]["action"] for a in low])
    assert all((round(p.x / 0.25), round(p.z / 0.25)) in lattice for p in poses)
    assert all(-30 <= p.horizon <= 60 for p in poses)
    for h in d["plan"]["high_pddl"]:
        if h["discrete_action"]["action"] != "GotoLocation":
            continue
        idx = [k for k, a in enumerate(low) if a["high_idx"] == h["high_idx"]]
        assert idx and all(low[k]["discrete_action"]["action"] in NAVIGATION_ACTIONS for k in idx)
        loc = tuple(int(v) for v in h["planner_action"]["location"].split("|")[1:])
        assert poses[idx[-1] + 1].as_loc() == loc


def check_masks(d: dict[str, Any]) -> None:
    """Each mask holds its point and bbox, and the projection of the target's id position when the target
    has not been moved yet (static receptacles always)."""
    init = d["scene"]["init_action"]
    pose = Pose(init["x"], init["z"], init["rotation"], init["horizon"])
    moved: set[str] = set()
    for a in d["plan"]["low_actions"]:
        act, args = a["discrete_action"]["action"], a["discrete_action"]["args"]
        if act in NAVIGATION_ACTIONS:
            pose = step_pose(pose, act)
            continue
        mask = decode_rle(args["mask"])
        col, row = args["point"]
        rows, cols = np.nonzero(mask)
        assert mask[row, col] and args["bbox"] == [cols.min(), rows.min() + 1, cols.max(), rows.max() + 1]
        api = a["api_action"]
        target = api["receptacleObjectId"] if act == "PutObject" else api["objectId"]
        if _target_key(target) not in moved:
            ref = parse_object_id(target)
            uv, depth = Camera(pose, init["y"] + 0.675).project(np.array([ref.position]))
            u, v = int(np.floor(uv[0, 0])), int(np.floor(uv[0, 1]))
            assert depth[0] > 0 and 0 <= u < 300 and 0 <= v < 300 and mask[v, u], (act, target)
        if act == "PickupObject":
            moved.add(_target_key(api["objectId"]))


def _target_key(object_id: str) -> str:
    return "|".join(object_id.split("|")[:4])


def test_goto_poses_and_lattice(synth_root: Path) -> None:
    for _, d in _trajs(synth_root):
        check_navigation(synth_root, d)


def test_masks_contain_the_projected_target(synth_root: Path) -> None:
    for _, d in _trajs(synth_root):
        check_masks(d)


def test_objects_lie_within_the_voxel_grid(synth_root: Path) -> None:
    for _, d in _trajs(synth_root):
        pts = _layout(synth_root, d["scene"]["scene_num"])
        centre = np.round((pts.min(0) + pts.max(0)) / 2 / 0.25) * 0.25
        for p in d["scene"]["object_poses"]:
            assert np.hypot(p["position"]["x"] - centre[0], p["position"]["z"] - centre[1]) < 4.8


# --- coverage ----------------------------------------------------------------------------------------
def test_all_task_types_and_sliced_variants(synth_root: Path) -> None:
    docs = [d for _, d in _trajs(synth_root)]
    assert {d["task_type"] for d in docs} == set(TASK_TYPES)
    sliced = [d for d in docs if d["pddl_params"]["object_sliced"]]
    assert sliced
    for d in sliced:
        acts = [h["discrete_action"]["action"] for h in d["plan"]["high_pddl"]]
        assert "SliceObject" in acts
        assert any("Sliced_" in a["api_action"].get("objectId", "") for a in d["plan"]["low_actions"])


def test_unseen_scenes_are_disjoint_from_train(synth_root: Path) -> None:
    scenes: dict[str, set[int]] = defaultdict(set)
    for path, d in _trajs(synth_root):
        scenes[Path(path).parts[-4]].add(d["scene"]["scene_num"])
    assert scenes["valid_unseen"] and scenes["train"]
    assert not scenes["valid_unseen"] & (scenes["train"] | scenes["valid_seen"])
    assert scenes["valid_seen"] <= scenes["train"]


def test_targets_per_kind_limits_targets_and_covers_unseen(tmp_path: Path) -> None:
    """With targets_per_kind = 4 every task's object_target is one of the first 4 pickupable classes of its room
    kind's pool (the kind read from the floor-plan number), and valid_unseen asks for no class train never named;
    the default draws from the whole pool (more classes than that)."""
    from alfredmat.alfred.vocab import PICKUPABLE
    from alfredmat.synth.spec import KINDS

    run(SynthConfig(tmp_path / "few", 12, 8, 0, targets_per_kind=4))
    allowed = {k.base // 100: [c for c in k.pool if c in PICKUPABLE][:4] for k in KINDS}
    targets: dict[str, set[str]] = defaultdict(set)
    for path, d in _trajs(tmp_path / "few"):
        target = d["pddl_params"]["object_target"]
        assert target in allowed[d["scene"]["scene_num"] // 100], (path, target)
        targets[Path(path).parts[-4]].add(target)
    assert targets["valid_unseen"] <= targets["train"]
    whole = {d["pddl_params"]["object_target"] for _, d in _trajs(_generate(tmp_path / "whole", 12, 8))}
    assert len(whole) > len(targets["train"] | targets["valid_seen"] | targets["valid_unseen"])
    with pytest.raises(ValueError, match="targets-per-kind"):
        SynthConfig(tmp_path / "bad", targets_per_kind=-1)


# --- the rest of the toolkit accepts it ------------------------------------------------------------
def check_preprocess(root: Path, out: Path) -> None:
    """Preprocessing rejects nothing."""
    from alfredmat.preprocess.run import PreprocessConfig
    from alfredmat.preprocess.run import run as preprocess

    reports = preprocess(PreprocessConfig(str(root), str(out), workers=1, show_progress=False))
    assert all(not r.rejected for r in reports), [r.rejected for r in reports]
    assert sum(r.counts["trajectories"] for r in reports) == len(_trajs(root))


def check_replay(root: Path, nav: str) -> None:
    """The expert's interactions replayed in the symbolic world succeed, and so does every episode."""
    from alfredmat.alfred.geometry import VoxelGrid
    from alfredmat.alfred.inventory import build_inventory
    from alfredmat.alfred.layout import load_layout
    from alfredmat.alfred.scene import build_scene
    from alfredmat.sim.episode import Runner
    from alfredmat.sim.expert import ExpertPolicy
    from alfredmat.sim.export import metadata
    from alfredmat.sim.goals import Targets, WrapperSets, goal_conditions
    from alfredmat.sim.loop import run_episode
    from alfredmat.sim.policy import EpisodeContext
    from alfredmat.sim.setup import expert_cells
    from alfredmat.sim.state import world_from_scene

    inventory = build_inventory(root)
    for path, _ in _trajs(root):
        t = read_trajectory(path)
        layout = load_layout(str(root / "gen" / "layouts"), t.scene_num)
        scene = build_scene(t, layout, inventory.static_ids(t.scene_num))
        world = world_from_scene(t, scene, expert_cells(t) if nav != "computed" else frozenset())
        runner = Runner(world, VoxelGrid.for_reachable(layout.reachable), observe=False)
        policy = ExpertPolicy(t, nav=nav, objects=world.objects, observes=False)
        history = run_episode(runner, policy, EpisodeContext(t.task_id, 0, ""))
        assert all(o.success for o in history), [(o.subgoal.action, o.reason) for o in history if not o.success]
        sets = WrapperSets(frozenset(world.heated), frozenset(world.cooled), frozenset(world.cleaned))
        s, ts = goal_conditions(t.task_type, Targets.from_pddl(t.pddl), metadata(world), sets)
        assert s == ts, (path, s, ts)


def test_preprocess_rejects_nothing(synth_root: Path, tmp_path: Path) -> None:
    check_preprocess(synth_root, tmp_path / "shards")


@pytest.mark.parametrize("nav", ["expert", "computed"])
def test_expert_replays_with_full_success(synth_root: Path, nav: str) -> None:
    check_replay(synth_root, nav)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1))
def test_property_any_seed_gives_valid_episodes(tmp_path_factory: pytest.TempPathFactory, seed: int) -> None:
    root = _generate(tmp_path_factory.mktemp("prop") / "root", scenes=4, episodes=2, seed=seed)
    docs = _trajs(root)
    assert len(docs) == 8
    for path, d in docs:
        read_trajectory(path)
        check_navigation(root, d)
        check_masks(d)
    check_preprocess(root, tmp_path_factory.mktemp("prop_shards"))
    check_replay(root, "expert")


# --- command line ------------------------------------------------------------------------------------
def test_cli_synth(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["synth", "--out", str(tmp_path / "cli"), "--scenes", "2",
                                   "--episodes-per-scene", "2", "--seed", "5"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "cli" / "data" / "splits" / "oct21.json").exists()
    help_text = CliRunner().invoke(app, ["synth", "--help"]).output
    assert "Example: alfredmat synth" in help_text
    bad = CliRunner().invoke(app, ["synth", "--out", str(tmp_path / "bad"), "--scenes", "0"])
    assert bad.exit_code == 2
