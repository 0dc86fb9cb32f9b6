"""ALFRED's subgoal evaluation (`eval --subgoals`): the expert's ceiling and the Stop floor on the real valid
folds, the conditions really tested, the fork equal to a fresh replay, resume, the CLI, a trained model."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
from test_alfred_domain import GOTO_EXCEPTIONS
from typer.testing import CliRunner

import alfredmat.evaluate.subgoals as sgjob
from alfredmat.alfred.geometry import Pose
from alfredmat.alfred.inventory import inventory_for
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.splits import AlfredRoot
from alfredmat.alfred.trajectory import read_trajectory
from alfredmat.cli import app
from alfredmat.evaluate.job import EvalConfig, select_episodes
from alfredmat.evaluate.subgoals import RESULTS_FILE, run_subgoals
from alfredmat.sim.episode import Runner
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Observation, Subgoal
from alfredmat.sim.setup import episode_world
from alfredmat.sim.subgoal_eval import (
    ALFRED_SUBGOALS,
    MIN_REACH_DISTANCE,
    ScriptedPolicy,
    SubgoalCheck,
    evaluable,
    evaluate_subgoals,
    parse_subgoals,
)

EVERY = 8  # ~100 episodes of each valid fold (the whole folds: docs/evaluation.md, "Subgoal evaluation")
ALFRED_TYPES = ("GotoLocation", "PickupObject", "PutObject", "CoolObject", "HeatObject", "CleanObject",
                "SliceObject", "ToggleObject")  # eval_subgoals.py's ALL_SUBGOALS
ENTRY_KEYS = {"trial", "type", "repeat_idx", "subgoal_idx", "subgoal_type", "subgoal_instr", "subgoal_success_spl",
              "subgoal_path_weighted_success_spl", "subgoal_path_len_weight"}


def _cfg(root: Path, split: str, out: Path, **kw) -> EvalConfig:
    return EvalConfig(str(root), split, str(out), **kw)


def _raw_counts(root: Path, split: str, every: int) -> tuple[dict[str, int], dict[tuple[str, int, int], int]]:
    """From the trajectory JSON itself (not the reader): evaluations per type over the chosen episodes, and
    the expert's low actions of each subgoal (the PLW weight)."""
    ar = AlfredRoot.find(root)
    counts: dict[str, int] = {}
    weight = {}
    for ep in select_episodes(ar.episodes(split), every):
        d = json.loads(Path(ar.traj_path(ep.split, ep.task)).read_text())
        high = d["plan"]["high_pddl"]
        for h in high:
            a = h["discrete_action"]["action"]
            k = h["high_idx"]
            if a in ("HeatObject", "CoolObject") and (k + 2 >= len(high) or "objectId" not in high[k + 2]["planner_action"]):
                continue  # ALFRED's test raises KeyError on these (`unscorable`)
            if a == "GotoLocation" and (f"{ep.split}/{ep.task}", k) in GOTO_EXCEPTIONS:
                continue  # ALFRED's data errors: the plan's loc is not where the expert ends
            if a in ALFRED_SUBGOALS:
                counts[a] = counts.get(a, 0) + 1
                weight[(d["task_id"], ep.repeat_idx, h["high_idx"])] = sum(
                    la["high_idx"] == h["high_idx"] for la in d["plan"]["low_actions"])
    return counts, weight


@pytest.mark.parametrize("split", ["valid_seen", "valid_unseen"])
def test_expert_scores_100_percent_with_alfred_keys(alfred_root: Path, tmp_path: Path, split: str) -> None:
    res = run_subgoals(_cfg(alfred_root, split, tmp_path, every=EVERY))
    counts, weight = _raw_counts(alfred_root, split, EVERY)
    assert set(res) >= {"successes", "failures", "results"}
    assert set(res["results"]) == set(ALFRED_SUBGOALS) | {"all"}
    for t in ALFRED_SUBGOALS:
        r = res["results"][t]
        assert set(r) == {"sr", "successes", "evals", "sr_plw"}
        assert r["evals"] == counts.get(t, 0), t
        if r["evals"]:
            assert r["sr"] == 1.0 and r["successes"] == r["evals"] and 0 < r["sr_plw"] <= 1.0, (t, r)
        else:
            assert r == {"sr": 0.0, "successes": 0, "evals": 0, "sr_plw": 0.0}
    assert all(res["results"][t]["evals"] > 0 for t in ALFRED_TYPES), "every ALFRED type occurs"
    assert res["results"]["all"]["evals"] == sum(counts.values()) and res["results"]["all"]["sr"] == 1.0
    entries = [e for t in res["successes"].values() for e in t]
    assert not any(res["failures"].values())
    for e in entries:
        assert ENTRY_KEYS <= set(e)
        assert e["subgoal_path_len_weight"] == weight[(e["trial"], e["repeat_idx"], e["subgoal_idx"])]
        assert e["subgoal_success_spl"] == pytest.approx(min(1.0, e["subgoal_path_len_weight"] / e["path_len"]))


@dataclass
class _Stop:
    observes: bool = True

    def reset(self, ctx: EpisodeContext) -> None:
        pass

    def next_subgoal(self, obs: Observation) -> Subgoal:
        return STOP_SUBGOAL


def test_stop_scores_zero(alfred_root: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(sgjob, "ScriptedPolicy", lambda rest: _Stop())
    for split in ("valid_seen", "valid_unseen"):
        res = run_subgoals(_cfg(alfred_root, split, tmp_path / split, every=2 * EVERY))
        a = res["results"]["all"]
        assert a["evals"] > 0 and a["successes"] == 0 and a["sr"] == 0.0 and a["sr_plw"] == 0.0
        failed = [e for t in res["failures"].values() for e in t]
        assert {e["end_reason"] for e in failed} == {"stop"}
        # a short GotoLocation may already hold at the hand-over: ALFRED tests it only after a navigation step
        assert any(e["held_at_handover"] for e in failed)


def test_skipping_the_subgoals_action_fails_it(alfred_root: Path, tmp_path: Path, monkeypatch) -> None:
    """The conditions are tested, not assumed: an expert that leaves out the first interaction from subgoal k
    on fails every interaction subgoal (its action is what makes the condition hold)."""
    monkeypatch.setattr(sgjob, "ScriptedPolicy", lambda rest: ScriptedPolicy(rest[1:]))
    kinds = ("PickupObject", "PutObject", "ToggleObject", "SliceObject")
    res = run_subgoals(_cfg(alfred_root, "valid_unseen", tmp_path, every=EVERY), kinds)
    for t in kinds:
        r = res["results"][t]
        assert r["evals"] > 0 and r["sr"] < 0.2, (t, r)


def _world(root: Path, split: str, index: int):
    ar = AlfredRoot.find(root)
    ep = ar.episodes(split)[index]
    traj = read_trajectory(ar.traj_path(ep.split, ep.task))
    layout = load_layout(str(ar.layouts), traj.scene_num)
    w = episode_world(traj, layout, inventory_for(root).static_ids(traj.scene_num), expert_path=True)
    return traj, Runner(w, layout.grid)


def test_fork_equals_fresh_replay(alfred_root: Path) -> None:
    """Evaluating every k of an episode from one replay gives each k what a replay up to k alone gives."""
    for index in (0, 500):
        traj, runner = _world(alfred_root, "valid_seen", index)
        ctx = EpisodeContext(traj.task_id, 0, traj.annotations[0].task_desc)
        ks = evaluable(traj, ALFRED_SUBGOALS)
        together = evaluate_subgoals(runner, traj, ks, "expert", ScriptedPolicy, ctx)
        for k, got in zip(ks, together, strict=True):
            traj2, fresh = _world(alfred_root, "valid_seen", index)
            assert evaluate_subgoals(fresh, traj2, [k], "expert", ScriptedPolicy, ctx) == [got]


def test_goto_condition_counts_steps_to_the_planner_pose() -> None:
    """ALFRED's GotoLocation test: fewer than min_reach_distance (3) steps from the planner's pose."""
    cells = frozenset((x, 0) for x in range(6))

    @dataclass
    class W:
        pose: Pose

    target = Pose(1.0, 0.0, 90, 30)  # cell (4, 0), facing +x, looking down 30°
    check = SubgoalCheck("GotoLocation", target=target, cells=cells)
    assert check.holds(W(Pose(1.0, 0.0, 90, 30)))
    assert check.holds(W(Pose(0.75, 0.0, 90, 15)))  # one MoveAhead, one LookDown: 2 steps
    assert check.holds(W(Pose(0.5, 0.0, 90, 30)))  # two MoveAheads
    assert not check.holds(W(Pose(0.25, 0.0, 90, 30)))  # three
    assert check.holds(W(Pose(1.0, 0.0, 270, 30)))  # two turns
    assert not check.holds(W(Pose(1.0, 0.0, 270, -15)))  # two turns, three LookDowns
    assert not SubgoalCheck("GotoLocation", target=Pose(2.0, 0.0, 90, 30), cells=cells).holds(W(target))  # off the lattice
    assert MIN_REACH_DISTANCE == 3


def test_resume_gives_the_same_records(alfred_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    run_subgoals(_cfg(alfred_root, "valid_unseen", out, every=40, limit=2))
    res = run_subgoals(_cfg(alfred_root, "valid_unseen", out, every=40, limit=4))
    ref = run_subgoals(_cfg(alfred_root, "valid_unseen", tmp_path / "ref", every=40, limit=4))
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 4
    assert res["results"] == ref["results"] and res["successes"] == ref["successes"]


def test_parse_subgoals() -> None:
    assert parse_subgoals("all") == ALFRED_SUBGOALS
    assert parse_subgoals("HeatObject,GotoLocation") == ("GotoLocation", "HeatObject")
    with pytest.raises(ValueError, match="Goto"):
        parse_subgoals("Goto")


def test_cli_subgoals(alfred_root: Path, tmp_path: Path) -> None:
    args = ["eval", "--policy", "expert", "--split", "unseen", "--alfred-root", str(alfred_root), "--every", "80",
            "--no-progress"]
    res = CliRunner().invoke(app, [*args, "--subgoals", "all", "--out", str(tmp_path / "a"), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["results"]["all"]["sr"] == 1.0 and (tmp_path / "a" / RESULTS_FILE).is_file()
    bad = CliRunner().invoke(app, [*args, "--subgoals", "Goto", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "Goto" in bad.output and "Traceback" not in bad.output


def test_a_trained_model_on_the_mini_alfred(tiny_alfred, tmp_path: Path) -> None:
    """The mode with a model: it runs, every requested subgoal is evaluated once, the keys are ALFRED's."""
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train

    root, shards = tiny_alfred
    run_dir = tmp_path / "tiny"
    train(resolve_config(str(run_dir), {"data.shards": str(shards / "train"), "lm.name": "tiny",
                                        "adversarial.perturb": "none", "max_steps": 6, "data.batch_size": 4,
                                        "progress": False, "seed": 0}))
    model = run_subgoals(_cfg(root, "seen", tmp_path / "m", policy="model", run=str(run_dir), max_subgoals=3, limit=4))
    expert = run_subgoals(_cfg(root, "seen", tmp_path / "e", limit=4))
    for t in (*ALFRED_SUBGOALS, "all"):
        m, e = model["results"][t], expert["results"][t]
        assert set(m) == {"sr", "successes", "evals", "sr_plw"} and m["evals"] == e["evals"]
        assert 0.0 <= m["sr"] <= 1.0 and 0.0 <= m["sr_plw"] <= 1.0
    assert expert["results"]["all"]["sr"] == 1.0 and model["results"]["all"]["evals"] > 0


def test_grid_eval_subgoals_feeds_the_report(tiny_alfred, tmp_path: Path) -> None:
    """`grid --eval-subgoals` evaluates each cell in the subgoal mode; the report shows its closed-loop column."""
    from test_grid import EVAL, TRAIN

    from alfredmat.grid import GridConfig, cell_commands, run_grid
    from alfredmat.report import build_report
    from alfredmat.report.render import render_markdown

    hlsm = [{"perturb": "none", "alpha": 0, "optimizer": "mat"}]
    cfg = GridConfig(str(tmp_path / "g"), str(tiny_alfred[1]), str(tiny_alfred[0]), hlsm, (0,), 1, TRAIN,
                     (*EVAL, "--max-subgoals", "2"), show_table=False, eval_subgoals="PickupObject,PutObject")
    cmds = cell_commands(cfg, cfg.specs()[0], resume=False)
    assert [c[c.index("--subgoals") + 1] for c in cmds if "--subgoals" in c] == ["PickupObject,PutObject"] * 2
    assert run_grid(cfg) == {"hlsm-s0": "done"}
    cell = tmp_path / "g" / "cells" / "hlsm-s0"
    res = json.loads((cell / "eval" / "valid_unseen" / "subgoals" / RESULTS_FILE).read_text())
    assert set(res["results"]) == {"PickupObject", "PutObject", "all"} and res["results"]["all"]["evals"] > 0
    assert "### Table 4 analog, closed loop" in render_markdown(build_report([cell]))
    with pytest.raises(ValueError, match="Goto"):
        GridConfig(str(tmp_path / "h"), "s", "r", hlsm, eval_subgoals="Goto")


def test_bench_gives_both_modes_costs(alfred_root: Path) -> None:
    from alfredmat.evaluate.subgoals import bench_subgoal_mode

    r = bench_subgoal_mode(str(alfred_root), "unseen", every=100, limit=3, subgoals=("PickupObject",))
    assert r["episodes"] == 3 and r["subgoal_evaluations"] >= 3
    assert r["task_s_per_episode"] > 0 and r["subgoal_s_per_episode"] > 0 and r["ratio"] > 0
    assert " cores" in r["cpu"]  # timings from different CPUs are not comparable: the figure names its machine
