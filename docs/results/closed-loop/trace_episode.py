"""Every low-level action of a model's closed-loop subgoal evaluation of one episode, with the world's answer.

Reruns `alfredmat eval --subgoals KINDS` of RUN on the episode at INDEX of a fold (the split's order, as in
episodes.jsonl) with the toolkit's own code, and prints one line per action: the step count, the action, its
target, the failure reason (None: it succeeded), what the agent holds, its camera horizon and the target's
position in the world. Written to see where CoolObject's actions go (README, "Named right is not achieved"):

    PYTHONPATH=. python docs/results/closed-loop/trace_episode.py RUN ALFRED_ROOT --split unseen --index 83

The evaluation records land in a temporary directory and are discarded.
"""

from __future__ import annotations

import argparse
import tempfile

from alfredmat.sim import episode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("alfred_root")
    p.add_argument("--split", default="unseen")
    p.add_argument("--index", type=int, required=True, help="the episode's place in the fold (0-based)")
    p.add_argument("--subgoals", default="CoolObject")
    a = p.parse_args()
    lines: list[tuple] = []
    real_step = episode.Runner.step

    def traced(self, action: str, target_id: str | None = None) -> str | None:
        why = real_step(self, action, target_id)
        w = self.world
        target = w.objects.get(target_id) if target_id else None
        lines.append((self.steps, action, target_id, why, w.held, round(w.pose.horizon),
                      tuple(round(v, 2) for v in target.position) if target else None))
        return why

    episode.Runner.step = traced
    from alfredmat.cli import main as cli

    with tempfile.TemporaryDirectory() as out:
        import sys

        # --every INDEX --limit 2: episodes 0 and INDEX (episode 0 acts only if it has a subgoal of KINDS)
        sys.argv = ["alfredmat", "eval", "--run", a.run, "--split", a.split, "--alfred-root", a.alfred_root,
                    "--subgoals", a.subgoals, "--every", str(max(a.index, 1)), "--limit", "2" if a.index else "1",
                    "--out", out, "--no-progress"]
        try:
            cli()
        except SystemExit:
            pass
    print("| step | action | target | failure | held | horizon | target at |\n|---|---|---|---|---|---|---|")
    for row in lines:
        print("| " + " | ".join("" if v is None else str(v) for v in row) + " |")


if __name__ == "__main__":
    main()
