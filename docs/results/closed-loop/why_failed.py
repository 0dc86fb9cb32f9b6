"""Why a closed-loop PickupObject or PutObject was not achieved: what the agent did after the hand-over.

ALFRED's tests are per object instance (PickupObject: the held object is the plan's; PutObject: the plan's
object is in the plan's receptacle), while a controller names a class and the world grounds it on the
instance its mask points at. This reruns `eval --subgoals PickupObject,PutObject` on a share of a fold with
the toolkit's own code, watching each subgoal the agent issues after the hand-over, and sorts the failures:

    PYTHONPATH=. python docs/results/closed-loop/why_failed.py RUN ALFRED_ROOT --split unseen --every 4

Prints a Markdown table; the evaluation records land in a temporary directory and are discarded.
"""

from __future__ import annotations

import argparse
import collections
import tempfile

import alfredmat.sim.subgoal_eval as sge
from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.subgoals import run_subgoals

_watch: dict = {"on": False, "outcomes": []}
counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)


def _execute(runner, sg, _real=sge.execute):
    out = _real(runner, sg)
    if _watch["on"]:
        _watch["outcomes"].append((out, runner.world.objects.get(out.object_id) if out.object_id else None))
    return out


def _agent(runner, check, *args, _real=sge._agent):
    _watch.update(on=True, outcomes=[])
    try:
        res = _real(runner, check, *args)
    finally:
        _watch["on"] = False
    counts[res.subgoal_type][classify(res, check, runner.world, _watch["outcomes"])] += 1
    return res


def classify(res, check, world, outcomes) -> str:
    """One failure's kind, from the agent's own subgoals after the hand-over."""
    if res.success:
        return "achieved"
    if res.end_reason == "expert_failed":
        return "replay failed"
    want = world.objects.get(check.object_id)
    want_type = want.object_type if want else None
    picks = [(o, obj) for o, obj in outcomes if o.subgoal.action == "PickupObject"]
    puts = [(o, obj) for o, obj in outcomes if o.subgoal.action == "PutObject"]
    if res.subgoal_type == "PickupObject":
        done = [obj for o, obj in picks if o.success and obj is not None]
        if any(obj.object_type == want_type for obj in done):
            return "picked up another instance of the class"
        if done:
            return "picked up only other classes"
        return "a pickup tried, none succeeded" if picks else "no pickup issued"
    rec = world.objects.get(check.receptacle_id)
    done = [obj for o, obj in puts if o.success and obj is not None]
    if any(rec is not None and obj.object_type == rec.object_type for obj in done):
        return "put into the class, another instance or another object"
    if done:
        return "put only into other classes"
    return "a put tried, none succeeded" if puts else "no put issued"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("alfred_root")
    ap.add_argument("--split", default="unseen")
    ap.add_argument("--every", type=int, default=4)
    args = ap.parse_args()
    sge.execute, sge._agent = _execute, _agent
    with tempfile.TemporaryDirectory() as tmp:
        cfg = EvalConfig(args.alfred_root, args.split, tmp, "model", run=args.run, every=args.every)
        run_subgoals(cfg, ("PickupObject", "PutObject"))
    print(f"| subgoal | ending (valid {args.split}, every {args.every}th episode) | evaluations | share |\n|---|---|---|---|")
    for kind, c in sorted(counts.items()):
        n = sum(c.values())
        for ending, k in c.most_common():
            print(f"| {kind} | {ending} | {k} | {100 * k / n:.1f} % |")


if __name__ == "__main__":
    main()
