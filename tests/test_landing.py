"""Where the world rests a put object, against where THOR drew it (the real valid splits).

The landing heights are fitted on train (tools/fit_landing_heights.py); valid is out of sample. For every
object the expert puts on a receptacle and picks up again from the same pose, the world's
position of the object, projected into the agent's camera at the pickup, is compared with the pickup's
interaction mask (THOR's own segmentation of the object). The projection (Camera.project) is not the
height rule's arithmetic, and the mask is ALFRED's data."""

from __future__ import annotations

import json

import numpy as np

from alfredmat.alfred.inventory import inventory_for
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.masks import rle_pixels
from alfredmat.alfred.scene import resolve_plan
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import read_trajectory
from alfredmat.alfred.vocab import INTERACTIONS
from alfredmat.preprocess.samples import REPLAY_LIMITS
from alfredmat.sim.episode import Runner
from alfredmat.sim.setup import episode_world


def _rows_off_the_mask(root: AlfredRoot, split: str) -> list[tuple[str, float, float]]:
    """Per put-then-pickup case: the receptacle's class and pivot height, and how many pixel rows the projected
    object lies above or below the mask's rows (0 inside them)."""
    out = []
    inventory = inventory_for(root.root)  # the furniture preprocess and evaluation place
    for task in group_by_task(root.episodes(split)):
        traj = read_trajectory(root.traj_path(split, task))
        layout = load_layout(str(root.layouts), traj.scene_num)
        world = episode_world(traj, layout, inventory.static_ids(traj.scene_num), expert_path=True)
        ids = resolve_plan(world.objects, traj)
        runner = Runner(world, layout.grid, REPLAY_LIMITS)
        runner.opening_spin()
        put_from: dict[str, tuple] = {}
        for la in traj.low:
            target = ids.get(la.target_id) if la.action in INTERACTIONS else None
            if la.action == "PickupObject" and target in put_from and put_from[target][0] == world.pose and la.mask:
                uv, _ = world.camera().project(np.array([world.objects[target].position]))
                rows, _ = rle_pixels(la.mask)
                out.append((*put_from[target][1:], float(max(rows.min() - uv[0, 1], uv[0, 1] - rows.max(), 0.0))))
            held = world.held
            assert (runner.step(la.action, target) if target else runner.step(la.action)) is None
            if la.action == "PutObject":
                rec = world.objects[target]
                put_from[held] = (world.pose, rec.object_type, rec.position[1])
    return out


def test_a_put_object_is_drawn_where_thor_drew_it(alfred_root):
    """On valid_seen + valid_unseen (225 cases: fridges, microwaves, sink basins) the object the world put
    projects within the rows of THOR's mask of it in two thirds of the cases (0.667 at the commit that fitted
    the table; world version 1, the pivot's height, 0.142: fridges 1 of 76, microwaves 0 of 76), and in most
    cases of each class the table fits (fridges 0.645, microwaves 0.947)."""
    root = AlfredRoot.find(alfred_root)
    cases = [c for split in ("valid_seen", "valid_unseen") for c in _rows_off_the_mask(root, split)]
    by_class: dict[str, list[float]] = {}
    for rec_type, _, off in cases:
        by_class.setdefault(rec_type, []).append(off)
    inside = {k: float(np.mean(np.array(v) == 0.0)) for k, v in by_class.items()}
    overall = float(np.mean([off == 0.0 for _, _, off in cases]))
    print(f"put-then-pickup cases: {len(cases)}; projected inside the mask's rows: {overall:.3f}; by class "
          + json.dumps({k: [len(by_class[k]), round(v, 3)] for k, v in sorted(inside.items())}))
    assert len(cases) >= 200 and overall >= 0.6
    assert inside["Fridge"] >= 0.5 and inside["Microwave"] >= 0.85
