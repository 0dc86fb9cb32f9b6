"""Containment evidence from the plans, used to fit and to measure the containment inference."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from alfredmat.alfred.inventory import inventory_for
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.scene import build_scene
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import TrajectoryError, read_trajectory


@dataclass(frozen=True)
class Evidence:
    """One picked object whose source receptacle the plan names."""

    task: str
    object_id: str
    object_type: str
    receptacle_id: str
    receptacle_type: str
    dh: float
    dy: float
    inferred_id: str | None  # what inference says with the evidence withheld


def containment_evidence(root: str, split: str, every: int = 1) -> Iterator[Evidence]:
    """Every evidenced first pickup of a split (every `every`-th trajectory)."""
    ar = AlfredRoot.find(root)
    inventory = inventory_for(ar.root)
    tasks = list(group_by_task(ar.episodes(split)))[::every]
    for task in tasks:
        try:
            traj = read_trajectory(ar.traj_path(split, task))
            layout = load_layout(str(ar.layouts), traj.scene_num)
        except TrajectoryError:
            continue
        static = inventory.static_ids(traj.scene_num)
        with_ev = build_scene(traj, layout, static, use_evidence=True)
        blind = build_scene(traj, layout, static, use_evidence=False)
        for oid, rid in with_ev.evidence.items():
            o, r = with_ev.objects.get(oid), with_ev.objects[rid]
            if o is None:
                continue
            d = o.position - r.position
            yield Evidence(task, oid, o.object_type, rid, r.object_type, float(np.hypot(d[0], d[2])),
                           float(d[1]), blind.objects[oid].parent)
