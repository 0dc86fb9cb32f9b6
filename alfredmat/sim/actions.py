"""THOR's seven interactions: preconditions (a failure returns its reason) and effects.

Each rule checks everything before it changes anything, so a failed action leaves the world as it was.
The wrapper sets follow ALFRED's environment wrapper (env/thor_env.py, `update_states`): a successful
ToggleObjectOn of anything whose id names a Microwave adds the contents of the scene's first Microwave to
`heated`; CloseObject of a Fridge adds the first Fridge's contents to `cooled`; ToggleObjectOn of a Faucet
adds the contents of the *visible* SinkBasin closest to the faucet to `cleaned`. The wrapper replaces the
set by an empty one when that receptacle reports `receptacleObjectIds` = None; THOR reports a list
(empty or not) for every receptacle, so on our metadata (export.py) the sets only grow, as in THOR.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from alfredmat.alfred.containment import shipped_priors
from alfredmat.alfred.geometry import FOV_DEG, Pose
from alfredmat.alfred.landing import pivot_kind, shipped_landing_heights
from alfredmat.alfred.vocab import KNIVES, accepts
from alfredmat.sim.reach import reach_failure
from alfredmat.sim.state import Vec3, World, WorldObject

ReachRule = Callable[[Pose, str, Vec3], "str | None"]

# What a slice leaves: piece class and count, ids `<parent id>|<piece class>_<k>` for k = 1..count.
# Counts are the highest piece index any train plan touches (measured; pieces are numbered from 1).
SLICE_PIECES: dict[str, tuple[str, int]] = {
    "Apple": ("AppleSliced", 2), "Bread": ("BreadSliced", 8), "Lettuce": ("LettuceSliced", 7),
    "Potato": ("PotatoSliced", 8), "Tomato": ("TomatoSliced", 6), "Egg": ("EggCracked", 1),
}
# ALFRED's planner puts the slicing knife down in whatever receptacle it visits next (Fridge, Microwave,
# Cabinet, GarbageCan, Shelf: 421 puts over train + valid, the only puts outside VAL_RECEPTACLE_OBJECTS)
# and THOR, called with forceAction, takes it: knives go into any receptacle.
PLACE_ANYWHERE = KNIVES
PUT_NEAR_M = 1.0  # a put object lands on the receptacle at most this far from the agent


def interact(w: World, action: str, target_id: str, reach: ReachRule = reach_failure) -> str | None:
    """Apply one interaction to `target_id` (for PutObject: the receptacle); None on success."""
    rule = _RULES.get(action)
    if rule is None:
        return f"unknown interaction {action!r}"
    o = w.objects.get(target_id)
    if o is None or target_id in w.removed:
        return f"no object {target_id}"
    if w.in_hand(target_id) and action != "PickupObject":
        return "target is in the hand"
    if action != "PickupObject" and w.hidden(target_id):
        return "target is inside a closed receptacle"
    return rule(w, o, reach)


def touch_failure(w: World, o: WorldObject, reach: ReachRule = reach_failure) -> str | None:
    """None when the agent can touch `o`: from its openable.json pose (THOR-verified by ALFRED's
    planner, whatever the pivot says), or within reach and in view by `reach`."""
    planned = w.planner_poses.get(o.object_id)
    if planned is not None and (planned.x, planned.z, planned.rotation) == (w.pose.x, w.pose.z, w.pose.rotation):
        return None
    return reach(w.pose, o.object_type, o.position)


_touch = touch_failure


def _pickup(w: World, o: WorldObject, reach: ReachRule) -> str | None:
    if w.held is not None:
        return "hands are full"
    if not o.pickupable:
        return f"{o.object_type} is not pickupable"
    if w.hidden(o.object_id):
        return "inside a closed receptacle"
    why = _touch(w, o, reach)
    if why:
        return why
    w.detach(o.object_id)
    w.held = o.object_id
    return None


def _put(w: World, r: WorldObject, reach: ReachRule) -> str | None:
    if w.held is None:
        return "nothing in hand"
    held = w.objects[w.held]
    if not r.receptacle or not (accepts(r.object_type, held.object_type) or held.object_type in PLACE_ANYWHERE):
        return f"{r.object_type} does not accept {held.object_type}"
    if r.openable and not r.is_open:
        return f"{r.object_type} is closed"
    why = _touch(w, r, reach)
    if why:
        return why
    w.attach(held.object_id, r.object_id)
    w.move(held.object_id, _landing(w, r))
    w.held = None
    return None


BASE_LIFT_MIN_M = 0.3  # contents resting this far above a floor pivot mean the pivot is not the class's surface
VIEW_MARGIN_DEG = 5.0  # a height without evidence is kept this far inside the top and bottom of the view


def _landing(w: World, r: WorldObject) -> Vec3:
    """Where THOR leaves a put object: on the receptacle, on the side facing the agent (at most PUT_NEAR_M
    away), at `landing_height`."""
    rec = r.position
    dx, dz = rec[0] - w.pose.x, rec[2] - w.pose.z
    dh = math.hypot(dx, dz)
    x, z = (rec[0], rec[2]) if dh <= PUT_NEAR_M else (w.pose.x + dx * PUT_NEAR_M / dh, w.pose.z + dz * PUT_NEAR_M / dh)
    return (x, landing_height(r.object_type, rec[1], w.pose.horizon, w.camera_height, min(dh, PUT_NEAR_M)), z)


def landing_height(rec_type: str, pivot_y: float, horizon: int, camera_y: float, distance: float) -> float:
    """The height a put object rests at: its receptacle's pivot plus the offset ALFRED's images show for the
    class, the pivot's kind and the agent's horizon where train has the evidence (alfred/landing.py,
    data/landing_heights.json: fridges, microwaves, sink basins). Without it, a receptacle whose pivot is on
    the floor and whose contents typically rest well above it (the containment priors' `dy_typical` above
    BASE_LIFT_MIN_M: tables, desks, dressers, beds, sofas) holds it at that typical height, moved into the
    agent's view at `distance` (THOR puts an object where the agent sees the receptacle) and kept within the
    class's content range; any other receptacle at its pivot's height, which for counters and shelves is where
    contents rest (the generated mini-ALFRED's microwaves and sink basins take the fitted offsets too, its other
    receptacles their pivots; docs/evaluation.md, "Where a put object lands")."""
    kind = pivot_kind(pivot_y)
    fitted = shipped_landing_heights().get((kind, rec_type, horizon))
    if fitted is not None:
        return pivot_y + fitted
    prior = shipped_priors().get(rec_type)
    if kind != "floor" or prior is None or prior.dy_typical <= BASE_LIFT_MIN_M:
        return pivot_y
    half_fov = FOV_DEG / 2 - VIEW_MARGIN_DEG
    top = camera_y - distance * math.tan(math.radians(horizon - half_fov))
    lowest = horizon + half_fov
    bottom = camera_y - distance * math.tan(math.radians(lowest)) if lowest < 90 else -math.inf
    y = min(max(pivot_y + prior.dy_typical, bottom), top)
    return min(max(y, pivot_y + prior.dy_lo), pivot_y + prior.dy_hi)


def _switch(w: World, o: WorldObject, reach: ReachRule, able: str, flag: str, value: bool,
            already: str) -> str | None:
    """Open / close / toggle: the affordance, the current state, reach; then set the flag."""
    if not getattr(o, able):
        return f"{o.object_type} is not {able}"
    if getattr(o, flag) == value:
        return already
    why = _touch(w, o, reach)
    if why:
        return why
    setattr(o, flag, value)
    return None


def _open(w: World, o: WorldObject, reach: ReachRule) -> str | None:
    return _switch(w, o, reach, "openable", "is_open", True, "already open")


def _close(w: World, o: WorldObject, reach: ReachRule) -> str | None:
    why = _switch(w, o, reach, "openable", "is_open", False, "already closed")
    if why is None and "Fridge" in o.object_id:
        _update_set(w.cooled, _first_of_type(w, "Fridge"))
    return why


def _toggle_on(w: World, o: WorldObject, reach: ReachRule) -> str | None:
    why = _switch(w, o, reach, "toggleable", "is_toggled", True, "already on")
    if why is None and "Microwave" in o.object_id:
        _update_set(w.heated, _first_of_type(w, "Microwave"))
    elif why is None and "Faucet" in o.object_id:
        basin = _closest_visible(w, "SinkBasin", o)
        _update_set(w.cleaned, basin)
        for oid in basin.contents if basin is not None else ():
            w.objects[oid].is_dirty = False
    return why


def receptacle_object_ids(o: WorldObject) -> list[str] | None:
    """THOR's `receptacleObjectIds`: a list for every receptacle, None for anything else."""
    return list(o.contents) if o.receptacle else None


def _update_set(target: set[str], rec: WorldObject | None) -> None:
    """ALFRED's `s = s | set(ids) if ids is not None else set()`; no such receptacle: unchanged (ALFRED
    would raise, ending the episode)."""
    if rec is None:
        return
    ids = receptacle_object_ids(rec)
    if ids is None:
        target.clear()
    else:
        target.update(ids)


def _first_of_type(w: World, object_type: str) -> WorldObject | None:
    """ALFRED's `get_objects_of_type(t, metadata)[0]`: the first in metadata (objectId) order."""
    return next((o for k, o in sorted(w.objects.items()) if o.object_type == object_type and k not in w.removed),
                None)


def _closest_visible(w: World, object_type: str, ref: WorldObject) -> WorldObject | None:
    """ALFRED's `get_obj_of_type_closest_to_obj`: among the visible objects of the type, the closest to `ref`."""
    cands = [o for o in w.objects.values() if o.object_type == object_type and is_visible(w, o)]
    return min(cands, key=lambda b: math.dist(b.position, ref.position)) if cands else None


def is_visible(w: World, o: WorldObject) -> bool:
    """THOR's `visible` flag: in view within the visibility distance, not hidden, not in the hand."""
    if o.object_id in w.removed or w.in_hand(o.object_id) or w.hidden(o.object_id):
        return False
    return touch_failure(w, o) is None


def _toggle_off(w: World, o: WorldObject, reach: ReachRule) -> str | None:
    return _switch(w, o, reach, "toggleable", "is_toggled", False, "already off")


def _slice(w: World, o: WorldObject, reach: ReachRule) -> str | None:
    if w.held is None or w.objects[w.held].object_type not in KNIVES:
        return "slicing needs a knife in hand"
    if not o.sliceable or o.is_sliced:
        return f"{o.object_type} cannot be sliced"
    why = _touch(w, o, reach)
    if why:
        return why
    _make_pieces(w, o)
    return None


def _make_pieces(w: World, o: WorldObject) -> None:
    """Replace a sliced object by its pieces, in the same receptacle and at the same place."""
    cls, count = SLICE_PIECES[o.object_type]
    parent = o.parent
    for k in range(1, count + 1):
        pid = f"{o.object_id}|{cls}_{k}"
        w.objects[pid] = WorldObject(pid, cls, o.position)
        if parent is not None:
            w.attach(pid, parent)
    o.is_sliced = True
    w.detach(o.object_id)
    w.removed.add(o.object_id)


_RULES = {
    "PickupObject": _pickup,
    "PutObject": _put,
    "OpenObject": _open,
    "CloseObject": _close,
    "ToggleObjectOn": _toggle_on,
    "ToggleObjectOff": _toggle_off,
    "SliceObject": _slice,
}
