"""THOR's interaction rules, the wrapper sets, reach, navigation and the episode limits (tiny world)."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import oid, runner, tiny_world

from alfredmat.alfred.geometry import Pose
from alfredmat.sim.actions import interact
from alfredmat.sim.loop import execute, run_episode
from alfredmat.sim.navigation import exploration_waypoints, plan_path
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Observation, Subgoal
from alfredmat.sim.reach import reach_failure


def test_pickup_needs_empty_hands_and_reach():
    w = tiny_world()
    assert interact(w, "PickupObject", oid(w, "Apple")) is None
    assert w.held == oid(w, "Apple") and oid(w, "Apple") not in w.objects[oid(w, "CounterTop")].contents
    assert interact(w, "PickupObject", oid(w, "Knife")) == "hands are full"
    assert "not pickupable" in interact(tiny_world(), "PickupObject", oid(w, "CounterTop"))
    far = tiny_world()
    assert interact(far, "PickupObject", oid(far, "DeskLamp")) is not None


def test_pickup_from_closed_receptacle_fails_until_opened():
    w = tiny_world()
    mug = oid(w, "Mug")
    assert interact(w, "PickupObject", mug) == "inside a closed receptacle"
    assert interact(w, "OpenObject", oid(w, "Fridge")) is None
    assert interact(w, "PickupObject", mug) is None


def test_put_into_incompatible_receptacle_fails():
    w = tiny_world()
    interact(w, "PickupObject", oid(w, "Apple"))
    assert "does not accept" in interact(w, "PutObject", oid(w, "Toaster"))
    assert w.held == oid(w, "Apple")
    assert interact(w, "PutObject", oid(w, "Fridge")) == "Fridge is closed"
    assert interact(w, "PutObject", oid(w, "Pot")) is None
    assert oid(w, "Apple") in w.objects[oid(w, "Pot")].contents and w.held is None


def test_a_put_object_rests_where_alfreds_images_show_it():
    """A fridge's position is its base (objectId y = 0.00): the apple put in it from horizon 30 rests at the
    height the shipped table fitted for a fridge at that horizon (read here from the JSON file), in the agent's
    view; at the pivot's height (the old rule) it would lie out of that view. A microwave's raised pivot gets its
    own fitted offset; a counter, with no evidence, keeps its pivot's height."""
    import json

    from alfredmat.alfred.landing import LANDING_FILE

    w = tiny_world()
    apple, fridge = oid(w, "Apple"), oid(w, "Fridge")
    interact(w, "PickupObject", apple)
    interact(w, "OpenObject", fridge)
    assert w.pose.horizon == 30 and interact(w, "PutObject", fridge) is None
    heights = json.loads(LANDING_FILE.read_text())["heights"]
    fitted = heights["floor"]["Fridge"]["30"]["dy"]
    assert fitted > 0.5 and w.objects[apple].position[1] == pytest.approx(0.0 + fitted)
    x, y, z = w.objects[apple].position
    assert w.camera().in_view(np.array([[x, y, z], [x, 0.0, z]])).tolist() == [True, False]
    interact(w, "PickupObject", oid(w, "Knife"))
    interact(w, "OpenObject", oid(w, "Microwave"))
    assert interact(w, "PutObject", oid(w, "Microwave")) is None  # a raised pivot: its own fitted offset
    assert w.objects[oid(w, "Knife")].position[1] == pytest.approx(0.9 + heights["raised"]["Microwave"]["30"]["dy"])
    interact(w, "PickupObject", oid(w, "Knife"))
    assert interact(w, "PutObject", oid(w, "CounterTop")) is None  # no evidence, not a floor pivot: the pivot
    assert w.objects[oid(w, "Knife")].position[1] == w.objects[oid(w, "CounterTop")].position[1]


@pytest.mark.parametrize("horizon", [-30, -15, 0, 15, 45])
def test_without_evidence_a_put_object_rests_in_view_within_the_content_range(horizon):
    """At a horizon the table has no fridge height for, the apple rests within the fridge's content range
    (the priors' JSON file) and inside the agent's view (the camera's own projection, not the rule's
    arithmetic), as near the typical content height as that allows."""
    import json

    from alfredmat.alfred.containment import PRIORS_FILE
    from alfredmat.alfred.landing import LANDING_FILE

    assert str(horizon) not in json.loads(LANDING_FILE.read_text())["heights"]["floor"]["Fridge"]
    prior = json.loads(PRIORS_FILE.read_text())["Fridge"]
    w = tiny_world()
    apple, fridge = oid(w, "Apple"), oid(w, "Fridge")
    interact(w, "PickupObject", apple)
    interact(w, "OpenObject", fridge)
    w.pose = Pose(w.pose.x, w.pose.z, w.pose.rotation, horizon)
    assert interact(w, "PutObject", fridge) is None
    x, y, z = w.objects[apple].position
    assert prior["dy_lo"] - 1e-9 <= y <= prior["dy_hi"] + 1e-9
    assert w.camera().in_view(np.array([[x, y, z]])).tolist() == [True]
    if w.camera().in_view(np.array([[x, prior["dy_typical"], z]]))[0]:
        assert y == pytest.approx(prior["dy_typical"])  # nothing to move: the typical height is seen


def test_knife_goes_anywhere_like_alfreds_planner():
    w = tiny_world()
    interact(w, "PickupObject", oid(w, "Knife"))
    interact(w, "OpenObject", oid(w, "Microwave"))
    assert interact(w, "PutObject", oid(w, "Microwave")) is None


def test_slice_needs_a_knife_and_makes_pieces():
    w = tiny_world()
    apple = oid(w, "Apple")
    assert interact(w, "SliceObject", apple) == "slicing needs a knife in hand"
    interact(w, "PickupObject", oid(w, "Knife"))
    assert interact(w, "SliceObject", apple) is None
    pieces = [k for k in w.objects if k.startswith(apple + "|AppleSliced_")]
    assert sorted(pieces) == [f"{apple}|AppleSliced_1", f"{apple}|AppleSliced_2"]
    assert all(w.objects[p].parent == oid(w, "CounterTop") for p in pieces)
    assert apple in w.removed and interact(w, "SliceObject", apple) is not None


def test_wrapper_sets_heat_cool_clean():
    w = tiny_world()
    apple, mw, fridge = oid(w, "Apple"), oid(w, "Microwave"), oid(w, "Fridge")
    interact(w, "PickupObject", apple)
    interact(w, "OpenObject", mw)
    interact(w, "PutObject", mw)
    assert interact(w, "CloseObject", mw) is None and apple not in w.heated
    assert interact(w, "ToggleObjectOn", mw) is None and apple in w.heated
    assert interact(w, "ToggleObjectOn", mw) == "already on"
    interact(w, "OpenObject", mw)
    interact(w, "PickupObject", apple)
    interact(w, "OpenObject", fridge)
    interact(w, "PutObject", fridge)
    assert apple not in w.cooled and interact(w, "CloseObject", fridge) is None and apple in w.cooled
    w2 = tiny_world()
    interact(w2, "PickupObject", oid(w2, "Pot"))
    interact(w2, "PutObject", oid(w2, "SinkBasin"))
    assert interact(w2, "ToggleObjectOn", oid(w2, "Faucet")) is None and oid(w2, "Pot") in w2.cleaned


def test_reach_rejects_far_and_behind():
    pose = Pose(0.0, 0.0, 0, 30)
    assert reach_failure(pose, "Apple", (0.0, 0.9, 1.0)) is None
    assert "out of reach" in reach_failure(pose, "Apple", (0.0, 0.9, 2.5))
    assert "not in view" in reach_failure(pose, "Apple", (0.0, 0.9, -1.0))


def test_astar_counts_moves_turns_and_looks():
    cells = frozenset((i, j) for i in range(5) for j in range(5))
    path = plan_path(cells, Pose(0.0, 0.0, 0, 30), Pose(0.5, 0.5, 90, 45))
    assert len(path) == 2 + 2 + 1 + 1  # 4 moves, one turn, one look
    assert path.count("LookDown_15") == 1
    wall = cells - {(1, j) for j in range(4)}
    assert len(plan_path(wall, Pose(0.0, 0.0, 0, 30), Pose(0.5, 0.0, 90, 30))) > 4
    assert plan_path(cells, Pose(0.0, 0.0, 0, 30), Pose(9.0, 9.0, 0, 30)) is None


class _Repeat:
    """A policy that asks for the same subgoal forever."""

    observes = False

    def __init__(self, *subgoals: Subgoal) -> None:
        self.subgoals, self.i = subgoals, 0

    def reset(self, ctx: EpisodeContext) -> None:
        self.i = 0

    def next_subgoal(self, obs: Observation) -> Subgoal:
        self.i += 1
        return self.subgoals[(self.i - 1) % len(self.subgoals)]


def _ctx() -> EpisodeContext:
    return EpisodeContext("t", 0, "")


def test_ten_failures_end_the_episode():
    r = runner()
    out = run_episode(r, _Repeat(Subgoal("PickupObject", "Mug", object_id=oid(r.world, "Mug"))), _ctx())
    assert r.end_reason == "max_failures" and r.failures == 10 and len(out) == 10


def test_thousand_steps_end_the_episode():
    r = runner(max_failures=10**6)
    w = r.world
    far = [Subgoal("ToggleObjectOn", "DeskLamp", object_id=oid(w, "DeskLamp"), pose=Pose(x, x, 0, 30))
           for x in (0.0, 3.0)]
    run_episode(r, _Repeat(*far), _ctx())
    assert r.end_reason == "max_steps" and r.steps == 1000


def test_stop_and_max_subgoals():
    r = runner(max_subgoals=2)
    run_episode(r, _Repeat(STOP_SUBGOAL), _ctx())
    assert r.end_reason == "stop" and r.steps == 0
    r = runner(max_subgoals=2)
    run_episode(r, _Repeat(Subgoal("OpenObject", "Fridge", object_id=oid(r.world, "Fridge"))), _ctx())
    assert r.end_reason == "max_subgoals"


def test_grounding_explores_then_takes_most_mask_mass():
    r = runner(observe=True)
    r.world.pose = Pose(1.0, 1.0, 180, 30)  # facing away from everything
    r.seen.seen.clear()
    sg = Subgoal("PickupObject", "Apple")
    out = execute(r, sg)
    assert out.success and out.object_id == oid(r.world, "Apple") and out.steps > 1
    r2 = runner(observe=True)
    mask = np.zeros(61 * 61 * 10)
    pot = oid(r2.world, "Pot")
    mask[r2.grid.flat(np.array([r2.world.objects[pot].position]))[0]] = 1.0
    interact(r2.world, "PickupObject", oid(r2.world, "Apple"))
    assert execute(r2, Subgoal("PutObject", "Pot", mask=mask)).object_id == pot


def test_exploration_is_bounded():
    cells = frozenset((i, j) for i in range(40) for j in range(40))
    assert len(exploration_waypoints(cells, (0, 0), 6)) == 6
    r = runner(observe=True, explore_steps=20)
    out = execute(r, Subgoal("PickupObject", "Television"))
    assert not out.success and out.steps <= 20 and r.failures == 1


def test_exploration_looks_level_for_mounted_objects():
    """A wall cabinet 0.4 m above the camera is out of every view looking down (horizon 30): the opening spin
    misses it, and exploration finds it only by its level spin (as the mounted microwave of FloorPlan10)."""
    from alfredmat.sim.state import WorldObject

    w = tiny_world()
    cabinet = WorldObject("Cabinet|+02.00|+02.00|+02.80", "Cabinet", (2.0, 2.0, 2.8))
    w.objects[cabinet.object_id] = cabinet
    r = runner(w, observe=True)
    r.opening_spin()
    assert cabinet.object_id not in r.seen.seen and r.world.pose.horizon == 30
    out = execute(r, Subgoal("OpenObject", "Cabinet"))
    assert out.object_id == cabinet.object_id and out.steps > 1
