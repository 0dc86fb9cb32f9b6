"""The symbolic world on the real ALFRED data: expert replay, reach, containment, partial goals, CLI."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from alfredmat.alfred.evidence import containment_evidence
from alfredmat.alfred.geometry import Pose
from alfredmat.alfred.inventory import inventory_for
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import read_trajectory
from alfredmat.cli import app
from alfredmat.evaluate.job import EvalConfig, run
from alfredmat.sim.calibrate import interaction_offsets
from alfredmat.sim.episode import Limits, Runner
from alfredmat.sim.expert import ExpertPolicy, expert_subgoals
from alfredmat.sim.export import metadata
from alfredmat.sim.goals import Targets, WrapperSets, goal_conditions
from alfredmat.sim.loop import run_episode
from alfredmat.sim.policy import EpisodeContext
from alfredmat.sim.reach import reach_failure
from alfredmat.sim.setup import episode_world

# Episodes whose expert replay fails because of an error in ALFRED's own data: none found on
# valid_seen, valid_unseen or train (21,023 + 1,641 episodes replayed, SR = GC = 1).
KNOWN_DATA_ERRORS: dict[str, str] = {}


def _replay(root: Path, split: str, task: str, max_subgoals: int | None = None) -> tuple[int, int]:
    ar = AlfredRoot.find(root)
    traj = read_trajectory(ar.traj_path(split, task))
    layout = load_layout(str(ar.layouts), traj.scene_num)
    w = episode_world(traj, layout, inventory_for(root).static_ids(traj.scene_num), expert_path=True)
    r = Runner(w, layout.grid, Limits(max_subgoals=max_subgoals), observe=False)
    run_episode(r, ExpertPolicy(traj, objects=w.objects, observes=False), EpisodeContext(traj.task_id, 0, ""))
    sets = WrapperSets(frozenset(w.heated), frozenset(w.cooled), frozenset(w.cleaned))
    return goal_conditions(traj.task_type, Targets.from_pddl(traj.pddl), metadata(w), sets)


@pytest.mark.parametrize("split", ["seen", "unseen"])
def test_expert_replay_is_perfect(alfred_root: Path, tmp_path: Path, split: str) -> None:
    res = run(EvalConfig(str(alfred_root), split, str(tmp_path)))
    a = res["results"]["all"]
    bad = [f["trial"] for f in res["failures"] if f["trial"] not in KNOWN_DATA_ERRORS]
    assert not bad and not res["errors"]
    assert a["success"]["num_evals"] == {"seen": 820, "unseen": 821}[split]
    assert a["success"]["success_rate"] == 1.0 and a["goal_condition_success"]["goal_condition_success_rate"] == 1.0
    # L counts the opening spin (4 steps) on top of the expert's walk: PLW-SR 0.949 seen / 0.941 unseen
    assert 0.92 <= a["path_length_weighted_success_rate"] < 1.0
    assert set(res["results"]) == {"all", "pick_and_place_simple", "pick_two_obj_and_place", "look_at_obj_in_light",
                                   "pick_clean_then_place_in_recep", "pick_heat_then_place_in_recep",
                                   "pick_cool_then_place_in_recep", "pick_and_place_with_movable_recep"}
    lines = (tmp_path / "episodes.jsonl").read_bytes().splitlines()
    run(EvalConfig(str(alfred_root), split, str(tmp_path)))  # resume: nothing left to do
    assert (tmp_path / "episodes.jsonl").read_bytes().splitlines() == lines


def test_expert_with_computed_poses(alfred_root: Path, tmp_path: Path) -> None:
    """The world's own interaction poses (what a model will get) also replay every unseen episode."""
    res = run(EvalConfig(str(alfred_root), "unseen", str(tmp_path), expert_nav="computed"))
    assert res["results"]["all"]["success"]["success_rate"] == 1.0


def test_reach_admits_every_expert_interaction(alfred_root: Path) -> None:
    """Fitted on train; the expert's dead-reckoned poses on valid are valid by construction."""
    for split in ("valid_seen", "valid_unseen"):
        for cls, offs in interaction_offsets(str(alfred_root), split).items():
            for o in offs:  # rebuild a pose/position pair with the recorded offset
                p = (o.dh * math.sin(math.radians(o.bearing)), 0.9, o.dh * math.cos(math.radians(o.bearing)))
                assert reach_failure(Pose(0.0, 0.0, 0, 30), cls, p) is None, (split, cls, o)


def test_containment_inference_agrees_with_plan_evidence(alfred_root: Path) -> None:
    evs = [e for s in ("valid_seen", "valid_unseen") for e in containment_evidence(str(alfred_root), s)]
    agree = sum(e.inferred_id == e.receptacle_id for e in evs) / len(evs)
    assert len(evs) > 500 and agree >= 0.90, agree  # 0.915 of 555 (measured)


def _last_goal_action(traj) -> int:
    kinds = ("ToggleObjectOn",) if traj.task_type == "look_at_obj_in_light" else ("PutObject",)
    subs = expert_subgoals(traj)
    return max(i for i, s in enumerate(subs) if s.action in kinds)


def test_removing_the_final_interaction_fails(alfred_root: Path) -> None:
    """Stopping before the last Put (look_at: the lamp's ToggleObjectOn) fails, except in the rare plans
    where ALFRED's any-instance goal already held (another target already sits in a parent, or pieces
    sliced inside the parent)."""
    ar = AlfredRoot.find(alfred_root)
    pre_met, n = [], 0
    for split in ("valid_seen", "valid_unseen"):
        for task in group_by_task(ar.episodes(split)):
            traj = read_trajectory(ar.traj_path(split, task))
            s, ts = _replay(alfred_root, split, task, max_subgoals=_last_goal_action(traj))
            n += 1
            if s == ts:
                pre_met.append(task)
    assert len(pre_met) <= 0.02 * n, pre_met


# For each task type: the prefix that ends at the first subgoal matching (action, class), and the
# goal conditions that prefix must meet (non-sliced trajectories whose parent is not the tool).
PARTIAL = {
    "pick_and_place_simple": (None, 0),
    "pick_two_obj_and_place": (("PutObject", "parent"), 1),
    "look_at_obj_in_light": (("PickupObject", "object"), 1),
    "pick_heat_then_place_in_recep": (("ToggleObjectOn", "Microwave"), 1),
    "pick_cool_then_place_in_recep": (("CloseObject", "Fridge", "after put"), 1),
    "pick_clean_then_place_in_recep": (("ToggleObjectOn", "Faucet"), 1),
    "pick_and_place_with_movable_recep": (("PutObject", "mrecep"), 1),
}


def _prefix(traj, rule) -> int:
    subs, p = expert_subgoals(traj), traj.pddl
    if rule is None:
        return 0
    cls = {"parent": p.parent_target, "object": p.object_target, "mrecep": p.mrecep_target}.get(rule[1], rule[1])
    put_seen = False
    for i, s in enumerate(subs):
        put_seen |= s.action == "PutObject" and s.object_class == cls
        if s.action == rule[0] and s.object_class == cls and (len(rule) < 3 or put_seen):
            return i + 1
    raise AssertionError("rule does not apply")


def test_partial_plans_give_partial_goal_conditions(alfred_root: Path) -> None:
    ar = AlfredRoot.find(alfred_root)
    checked = set()
    for task in group_by_task(ar.episodes("valid_seen")):
        traj = read_trajectory(ar.traj_path("valid_seen", task))
        p = traj.pddl
        if traj.task_type in checked or p.object_sliced or p.parent_target in ("Fridge", "Microwave", "SinkBasin"):
            continue
        rule, want = PARTIAL[traj.task_type]
        s, ts = _replay(alfred_root, "valid_seen", task, max_subgoals=_prefix(traj, rule))
        assert (s, ts) == (want, {"pick_and_place_simple": 1, "pick_two_obj_and_place": 2,
                                  "look_at_obj_in_light": 2}.get(traj.task_type, 3)), task
        checked.add(traj.task_type)
    assert checked == set(PARTIAL)


def test_dumped_states_rescore_and_partial_runs(alfred_root: Path, tmp_path: Path) -> None:
    res = run(EvalConfig(str(alfred_root), "seen", str(tmp_path), limit=12, max_subgoals=2, dump_states=True))
    files = sorted((tmp_path / "states").glob("*.json"))
    assert len(files) == 12
    for f in files:
        st = json.loads(f.read_text())
        assert {"objectId", "receptacleObjectIds", "parentReceptacles", "isSliced", "visible"} <= set(
            st["metadata"]["objects"][0])
        t = Targets(st["pddl_params"]["object_target"] + ("Sliced" if st["pddl_params"]["object_sliced"] else ""),
                    st["pddl_params"]["parent_target"], st["pddl_params"]["mrecep_target"],
                    st["pddl_params"]["toggle_target"])
        sets = WrapperSets(*(frozenset(st[k]) for k in ("heated_objects", "cooled_objects", "cleaned_objects")))
        assert list(goal_conditions(st["task_type"], t, st["metadata"], sets)) == st["goal_conditions_met"]
    assert res["results"]["all"]["success"]["success_rate"] < 1.0


def test_cli_refuses_tests_and_bad_policies(alfred_root: Path, tmp_path: Path) -> None:
    cli = CliRunner()
    r = cli.invoke(app, ["eval", "--policy", "expert", "--split", "tests_seen", "--alfred-root", str(alfred_root),
                         "--out", str(tmp_path)])
    assert r.exit_code == 2 and "no plans" in r.output
    r = cli.invoke(app, ["eval", "--policy", "model", "--alfred-root", str(alfred_root), "--out", str(tmp_path)])
    assert r.exit_code == 2 and "needs --run" in r.output
    r = cli.invoke(app, ["eval", "--policy", "oracle", "--alfred-root", str(alfred_root), "--out", str(tmp_path)])
    assert r.exit_code == 2 and "'oracle' is not one of" in r.output  # a usage error, as every bad choice


def test_bad_trajectory_is_reported_and_the_rest_go_on(alfred_root: Path, tmp_path: Path, capsys) -> None:
    root = tmp_path / "root"
    (root / "data" / "json_2.1.0" / "valid_seen").mkdir(parents=True)
    (root / "gen").mkdir()
    os.symlink(alfred_root / "gen" / "layouts", root / "gen" / "layouts")
    good = AlfredRoot.find(alfred_root).episodes("valid_seen")[0]
    os.symlink(alfred_root / "data" / "json_2.1.0" / "valid_seen" / good.task.split("/")[0],
               root / "data" / "json_2.1.0" / "valid_seen" / good.task.split("/")[0])
    broken = root / "data" / "json_2.1.0" / "valid_seen" / "broken-task" / "trial_x"
    broken.mkdir(parents=True)
    (broken / "traj_data.json").write_text("{not json")
    (root / "data" / "splits").mkdir(parents=True)
    (root / "data" / "splits" / "oct21.json").write_text(json.dumps(
        {"valid_seen": [{"task": "broken-task/trial_x", "repeat_idx": 0}, {"task": good.task, "repeat_idx": 0}]}))
    inventory_for(root)  # built (and cached) once, with a notice of its own
    capsys.readouterr()
    res = run(EvalConfig(str(root), "seen", str(tmp_path / "out")))
    err = capsys.readouterr().err
    assert "broken-task/trial_x/traj_data.json: broken JSON" in err and len(err.strip().splitlines()) == 1
    assert res["results"]["all"]["success"]["num_evals"] == 1 and len(res["errors"]) == 1
    recs = [json.loads(x) for x in (tmp_path / "out" / "episodes.jsonl").read_bytes().splitlines()]
    assert [bool(r.get("error")) for r in recs] == [True, False]


@pytest.mark.slow
def test_expert_replay_train_is_perfect(alfred_root_train: Path, tmp_path: Path) -> None:
    res = run(EvalConfig(str(alfred_root_train), "train", str(tmp_path)))
    assert res["results"]["all"]["success"]["num_evals"] == 21023
    assert [f["trial"] for f in res["failures"] if f["trial"] not in KNOWN_DATA_ERRORS] == []
    assert res["results"]["all"]["goal_condition_success"]["goal_condition_success_rate"] == 1.0


def test_every_kth_episode_spreads_over_the_split(alfred_root: Path) -> None:
    from alfredmat.alfred.splits import AlfredRoot
    from alfredmat.evaluate.job import select_episodes

    eps = AlfredRoot.find(str(alfred_root)).episodes("valid_unseen")
    sub = select_episodes(eps, every=2)
    assert len(sub) == 411 and sub[1] == eps[2]
    assert {e.task.split("-")[0] for e in sub} == {e.task.split("-")[0] for e in eps}  # all 7 task types
    assert {e.task.split("/")[0].rsplit("-", 1)[-1] for e in sub} == {e.task.split("/")[0].rsplit("-", 1)[-1]
                                                                     for e in eps}  # all scenes
    assert select_episodes(eps, every=3, limit=5) == eps[0:15:3]
    with pytest.raises(ValueError, match="every"):
        EvalConfig(str(alfred_root), "unseen", "x", every=0)
