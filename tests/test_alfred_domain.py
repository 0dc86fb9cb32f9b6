"""The domain layer: vocabularies, geometry, masks, the trajectory reader, the scene."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alfredmat.alfred import geometry as g
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.masks import MaskError, decode_rle, encode_rle, lift_mask, rle_pixels
from alfredmat.alfred.plan import goto_checks
from alfredmat.alfred.splits import AlfredRoot, group_by_task
from alfredmat.alfred.trajectory import TrajectoryError, parse_object_id, read_trajectory
from alfredmat.alfred.vocab import ARGUMENT_CLASSES, CLASS_INDEX, SUBGOAL_TYPES, accepts

# GotoLocations whose dead-reckoned end differs from the planner's `loc` (ALFRED's own data: the
# planner's loc string disagrees with the actions it emitted; all but two in FloorPlan418).
GOTO_EXCEPTIONS = {
    ("train/pick_and_place_simple-Candle-None-Cabinet-418/trial_T20190907_190352_967068", 0),
    ("train/pick_and_place_simple-Candle-None-Toilet-418/trial_T20190907_184947_274026", 2),
    ("train/pick_and_place_simple-Candle-None-Toilet-418/trial_T20190907_185015_671728", 2),
    ("train/pick_and_place_simple-Candle-None-Toilet-418/trial_T20190908_030737_481017", 2),
    ("train/pick_and_place_simple-Pillow-None-ArmChair-321/trial_T20190908_104900_888704", 0),
    ("train/pick_and_place_simple-SprayBottle-None-Toilet-418/trial_T20190906_190906_143249", 2),
    ("train/pick_and_place_simple-SprayBottle-None-Toilet-418/trial_T20190906_190917_905379", 2),
    ("train/pick_two_obj_and_place-CreditCard-None-Drawer-213/trial_T20190909_020320_565413", 6),
    ("train/pick_two_obj_and_place-HandTowel-None-Toilet-418/trial_T20190907_072743_090195", 2),
    ("train/pick_two_obj_and_place-HandTowel-None-Toilet-418/trial_T20190907_072743_090195", 6),
    ("train/pick_two_obj_and_place-ToiletPaper-None-Toilet-418/trial_T20190910_045657_571849", 0),
    ("train/pick_two_obj_and_place-ToiletPaper-None-Toilet-418/trial_T20190910_045657_571849", 2),
    ("train/pick_two_obj_and_place-ToiletPaper-None-Toilet-418/trial_T20190910_045657_571849", 6),
    ("train/pick_two_obj_and_place-ToiletPaper-None-Toilet-418/trial_T20190910_062201_303964", 2),
    ("train/pick_two_obj_and_place-ToiletPaper-None-Toilet-418/trial_T20190910_062201_303964", 6),
    ("valid_seen/pick_and_place_simple-SprayBottle-None-Toilet-418/trial_T20190906_190942_706186", 2),
}


def _trajs(root: Path, split: str):
    ar = AlfredRoot.find(root)
    for task in group_by_task(ar.episodes(split)):
        yield f"{split}/{task}", read_trajectory(ar.traj_path(split, task))


# --- vocabularies -------------------------------------------------------------------------------
def test_vocab_shapes():
    assert SUBGOAL_TYPES[-1] == "Stop" and len(SUBGOAL_TYPES) == 8
    assert ARGUMENT_CLASSES[0] == "" and len(set(ARGUMENT_CLASSES)) == len(ARGUMENT_CLASSES)
    for c in ("Apple", "AppleSliced", "Faucet", "SinkBasin", "BathtubBasin"):
        assert c in CLASS_INDEX
    assert accepts("Fridge", "Apple") and not accepts("Fridge", "Laptop")
    assert accepts("CounterTop", "Mug") and not accepts("Mug", "Apple")


def test_every_real_interaction_target_is_in_the_vocabulary(alfred_root):
    missing = set()
    for split in ("valid_seen", "valid_unseen"):
        for _, t in _trajs(alfred_root, split):
            for la in t.low:
                if la.target_id:
                    cls = parse_object_id(la.target_id).object_type
                    if cls not in CLASS_INDEX:
                        missing.add(cls)
    assert not missing


# --- geometry -------------------------------------------------------------------------------------
def test_dead_reckoning_by_hand():
    p = g.Pose(1.0, 2.0, 90, 30)
    assert g.step_pose(p, "MoveAhead_25") == g.Pose(1.25, 2.0, 90, 30)
    assert g.step_pose(p, "RotateLeft_90") == g.Pose(1.0, 2.0, 0, 30)
    assert g.step_pose(p, "RotateRight_90").rotation == 180
    assert g.step_pose(p, "LookDown_15").horizon == 45
    poses = g.dead_reckon(g.Pose(0.0, 0.0, 0, 0), ["MoveAhead_25", "RotateRight_90", "MoveAhead_25"])
    assert poses[-1] == g.Pose(0.25, 0.25, 90, 0) and len(poses) == 4


def test_camera_projection_pinned():
    cam = g.Camera(g.Pose(0.0, 0.0, 0, 0), height=1.5)
    uv, depth = cam.project(np.array([[0.0, 1.5, 2.0], [1.0, 1.5, 2.0], [0.0, 0.5, 2.0]]))
    assert np.allclose(uv[0], [150, 150]) and np.isclose(depth[0], 2.0)
    assert np.isclose(uv[1, 0], 150 + g.FOCAL_PX * 0.5)  # +x is to the right when facing +z
    assert np.isclose(uv[2, 1], 150 + g.FOCAL_PX * 0.5)  # lower points are lower in the image
    down = g.Camera(g.Pose(0.0, 0.0, 0, 30), height=1.5)
    pt = down.unproject(np.array([10]), np.array([200]), 1.7)
    uv2, d2 = down.project(pt)
    assert np.allclose(uv2[0], [200.5, 10.5]) and np.isclose(d2[0], 1.7)


@given(st.floats(-5, 5), st.floats(-5, 5), st.sampled_from([0, 90, 180, 270]), st.sampled_from([-30, 0, 30, 60]),
       st.integers(0, 299), st.integers(0, 299), st.floats(0.2, 5))
@settings(max_examples=50, deadline=None)
def test_unproject_inverts_project(x, z, rot, hor, row, col, depth):
    cam = g.Camera(g.Pose(x, z, rot, hor), 1.576)
    uv, d = cam.project(cam.unproject(np.array([row]), np.array([col]), depth))
    assert np.allclose(uv[0], [col + 0.5, row + 0.5], atol=1e-6) and math.isclose(d[0], depth, rel_tol=1e-9)


def test_voxel_grid_contract():
    grid = g.VoxelGrid.for_reachable(np.array([[-1.0, 0.0], [2.0, 3.5]]))
    assert (grid.x0, grid.z0) == (0.5 - 7.625, 1.75 - 7.625)
    pt = np.array([[grid.x0 + 0.25 * 3 + 0.1, 0.25 * 2 + 0.1, grid.z0 + 0.25 * 5 + 0.1]])
    assert grid.flat(pt)[0] == (3 * 61 + 5) * 10 + 2
    assert np.allclose(grid.centres(grid.flat(pt)), pt + 0.025)
    assert grid.flat(np.array([[grid.x0 - 0.1, 0.0, grid.z0]]))[0] == -1


def test_goto_ends_at_loc(alfred_root):
    """Dead reckoning reproduces every GotoLocation's `loc` except ALFRED's listed data errors."""
    checks, failures = 0, set()
    for split in ("valid_seen", "valid_unseen"):
        for name, t in _trajs(alfred_root, split):
            for c in goto_checks(t):
                checks += 1
                if not c.ok:
                    failures.add((name, c.high_idx))
    assert failures <= GOTO_EXCEPTIONS
    assert 1 - len(failures) / checks >= 0.998


@pytest.mark.slow
def test_goto_ends_at_loc_train(alfred_root_train):
    checks, failures = 0, set()
    for name, t in _trajs(alfred_root_train, "train"):
        for c in goto_checks(t):
            checks += 1
            if not c.ok:
                failures.add((name, c.high_idx))
    assert failures == {e for e in GOTO_EXCEPTIONS if e[0].startswith("train/")}
    assert 1 - len(failures) / checks >= 0.998


def test_projection_lands_on_the_mask(alfred_root):
    """A first-picked object's objectId projects near its interaction-mask centroid (median few px)."""
    du, dv = [], []
    for _, t in _trajs(alfred_root, "valid_seen"):
        poses = g.dead_reckon(t.init_pose, [la.action for la in t.low])
        picked = set()
        for i, la in enumerate(t.low):
            if la.action == "PickupObject" and la.object_id not in picked:
                picked.add(la.object_id)
                uv, _ = g.Camera(poses[i], t.camera_height).project(np.array([parse_object_id(la.object_id).position]))
                rows, cols = np.nonzero(decode_rle(la.mask))
                du.append(abs(uv[0, 0] - cols.mean()))
                dv.append(abs(uv[0, 1] - rows.mean()))
    assert np.median(du) < 2 and np.median(dv) < 4  # measured: 1.4 px / 3.5 px


# --- masks --------------------------------------------------------------------------------------
def test_rle_wraps_rows():
    m = decode_rle([[299, 3]])
    assert m[0, 299] and m[1, 0] and m[1, 1] and m.sum() == 3
    with pytest.raises(MaskError):
        decode_rle([[89999, 2]])
    with pytest.raises(MaskError):
        decode_rle([[-1, 2]])


@given(st.lists(st.tuples(st.integers(0, 299), st.integers(0, 299)), max_size=50))
@settings(max_examples=50, deadline=None)
def test_rle_round_trip(pixels):
    mask = np.zeros((300, 300), bool)
    for r, c in pixels:
        mask[r, c] = True
    runs = encode_rle(mask)
    assert (decode_rle(runs) == mask).all()
    rows, cols = rle_pixels(runs)
    ref_rows, ref_cols = np.nonzero(mask)
    assert (rows == ref_rows).all() and (cols == ref_cols).all()


def test_lift_mask_at_depth():
    grid = g.VoxelGrid(x0=-7.625, z0=-7.625)
    cam = g.Camera(g.Pose(0.0, 0.0, 0, 0), 1.5)
    mask = np.zeros((300, 300), bool)
    mask[145:155, 145:155] = True
    vox = lift_mask(encode_rle(mask), cam, 2.0, grid)
    centre = grid.flat(np.array([[0.0, 1.5, 2.0]]))[0]
    assert centre in vox and len(vox) <= 4


# --- trajectory reader --------------------------------------------------------------------------
def test_object_ids():
    r = parse_object_id("Sink|-01.99|+01.14|-00.98|SinkBasin")
    assert r.object_type == "SinkBasin" and r.parent_type == "Sink" and r.position == (-1.99, 1.14, -0.98)
    assert parse_object_id("Apple|00.00|+00.93|-01.20|AppleSliced_3").object_type == "AppleSliced"
    for bad in ("Apple", "Apple|1|2|3", "Apple|+0.1|x|+0.2", "", "Apple|+00.10|+00.20"):
        with pytest.raises(TrajectoryError):
            parse_object_id(bad)


def test_reader_on_real_files(alfred_root):
    ar = AlfredRoot.find(alfred_root)
    n = 0
    for split in ("valid_seen", "valid_unseen", "tests_seen"):
        for task in list(group_by_task(ar.episodes(split)))[:40]:
            t = read_trajectory(ar.traj_path(split, task))
            assert t.has_plan == (not split.startswith("tests"))
            n += 1
    assert n == 120


def test_reader_rejects_bad_files(tmp_path, alfred_root):
    ar = AlfredRoot.find(alfred_root)
    task = ar.episodes("valid_seen")[0].task
    good = json.loads(ar.traj_path("valid_seen", task).read_text())
    cases = {
        "empty": b"",
        "broken": b'{"task_id": ',
        "utf8": b'{"task_id": "\xff"}',
        "nan": json.dumps(good).replace('"x": ' + json.dumps(good["scene"]["init_action"]["x"]), '"x": NaN', 1).encode(),
    }
    reasons = {}
    for name, data in cases.items():
        p = tmp_path / f"{name}.json"
        p.write_bytes(data)
        with pytest.raises(TrajectoryError) as e:
            read_trajectory(p)
        reasons[name] = str(e.value)
    assert reasons["empty"] == "empty file" and "broken JSON" in reasons["broken"]
    assert "UTF-8" in reasons["utf8"] and "NaN" in reasons["nan"]


def test_scene_objects_and_layout(alfred_root):
    ar = AlfredRoot.find(alfred_root)
    from alfredmat.alfred.inventory import inventory_for
    from alfredmat.alfred.scene import build_scene, resolve_id

    inventory = inventory_for(alfred_root)
    for _, t in list(_trajs(alfred_root, "valid_unseen"))[:20]:
        lay = load_layout(str(ar.layouts), t.scene_num)
        scene = build_scene(t, lay, inventory.static_ids(t.scene_num))
        for la in t.low:
            if la.action in ("PickupObject", "PutObject") and "Sliced" not in la.target_id:
                assert resolve_id(scene.objects, la.target_id) in scene.objects
        for o in scene.objects.values():
            ix, iz, _ = lay.grid.cell(o.position[None])
            assert 0 <= ix[0] < 61 and 0 <= iz[0] < 61


def test_containment_inference_agrees_with_the_plan(alfred_root):
    """Initial containment inferred with the plan's evidence withheld (priors fitted on train)."""
    from alfredmat.alfred.evidence import containment_evidence

    ev = [e for s in ("valid_seen", "valid_unseen") for e in containment_evidence(str(alfred_root), s)]
    agree = sum(e.inferred_id == e.receptacle_id for e in ev) / len(ev)
    print(f"containment agreement: {agree:.3f} over {len(ev)} evidenced pickups")
    assert len(ev) > 500 and agree >= 0.90
