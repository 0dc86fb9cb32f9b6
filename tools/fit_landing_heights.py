"""Refit the shipped landing heights (alfredmat/alfred/data/landing_heights.json).

    python tools/fit_landing_heights.py ALFRED_ROOT [--split train]

Replays every expert demo of the split in the symbolic world and, for each object put on a receptacle and
later picked up again from the same pose, takes the height THOR drew it at (alfred.landing.implied_height: the
pickup mask's centroid ray at the landing's horizontal distance) relative to the receptacle's pivot; fits the
per-(pivot kind, class, horizon) medians with alfred.landing.fit_landing_heights and overwrites the shipped
table. The heights the world assigns do not enter the evidence (only the landing's horizontal position does).
A maintenance script: the library only reads the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

from alfredmat.alfred.geometry import Pose
from alfredmat.alfred.inventory import inventory_for
from alfredmat.alfred.landing import LANDING_FILE, MIN_EVIDENCE, fit_landing_heights, implied_height, pivot_kind
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.scene import resolve_plan
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import Trajectory, TrajectoryError, read_trajectory
from alfredmat.alfred.vocab import INTERACTIONS
from alfredmat.preprocess.samples import REPLAY_LIMITS
from alfredmat.sim.episode import Runner
from alfredmat.sim.setup import episode_world
from alfredmat.util.progress import progress_bar


def put_then_pickup(traj: Trajectory, layouts: Path, static_ids: Iterable[str]) -> list[tuple[str, str, int, float]]:
    """(pivot kind, receptacle class, horizon, height above its pivot) for each put that the expert picks up
    again from the pose it put it from."""
    layout = load_layout(str(layouts), traj.scene_num)
    world = episode_world(traj, layout, static_ids, expert_path=True)
    ids = resolve_plan(world.objects, traj)
    runner = Runner(world, layout.grid, REPLAY_LIMITS)
    runner.opening_spin()
    pending: dict[str, tuple[str, float, Pose, tuple]] = {}
    out = []
    for la in traj.low:
        target = ids.get(la.target_id) if la.action in INTERACTIONS else None
        if la.action == "PickupObject" and target in pending and la.mask:
            rec_type, pivot_y, pose, landing = pending.pop(target)
            if world.pose == pose:
                dy = implied_height(world.camera(), la.mask, landing[0], landing[2]) - pivot_y
                out.append((pivot_kind(pivot_y), rec_type, pose.horizon, dy))
        held = world.held
        failure = runner.step(la.action, target) if target is not None else runner.step(la.action)
        if failure:  # preprocess rejects such a demo too
            raise TrajectoryError(f"{la.action} fails in the symbolic world: {failure}")
        if la.action == "PutObject" and held is not None:
            rec = world.objects[target]
            pending[held] = (rec.object_type, rec.position[1], world.pose, world.objects[held].position)
    return out


def main(argv: list[str] | None = None) -> None:
    """Collect the split's evidence and write the shipped table."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("root", help="ALFRED data root (data/json_2.1.0, data/splits, gen/layouts)")
    ap.add_argument("--split", default="train")
    args = ap.parse_args(argv)
    root = AlfredRoot.find(args.root)
    tasks = list(group_by_task(root.episodes(args.split)))
    inventory = inventory_for(root.root)  # the furniture preprocess and evaluation place
    samples: dict[tuple[str, str, int], list[float]] = defaultdict(list)
    skipped = 0
    with progress_bar(f"landing evidence {args.split}", len(tasks), "traj") as advance:
        for task in tasks:
            try:
                traj = read_trajectory(root.traj_path(args.split, task))
                if traj.has_plan:
                    for kind, rec_type, horizon, dy in put_then_pickup(traj, root.layouts,
                                                                       inventory.static_ids(traj.scene_num)):
                        samples[(kind, rec_type, horizon)].append(dy)
            except (TrajectoryError, OSError):
                skipped += 1
            advance(1)
    heights = fit_landing_heights(samples)
    table = {"provenance": {"command": "python tools/fit_landing_heights.py ALFRED_ROOT --split " + args.split,
                            "split": args.split, "trajectories": len(tasks), "not_replayed": skipped,
                            "min_evidence": MIN_EVIDENCE,
                            "cases": {f"{k} {c}@{h}": len(v) for (k, c, h), v in sorted(samples.items())}},
             "heights": heights}
    LANDING_FILE.write_text(json.dumps(table, indent=1) + "\n")
    print(f"wrote {LANDING_FILE}: {json.dumps(heights)}", file=sys.stderr)


if __name__ == "__main__":
    main()
