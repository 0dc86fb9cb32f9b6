"""ALFRED's goal conditions (env/tasks.py), computed on AI2-THOR-style metadata.

Kept deliberately literal, quirks included: objects are matched by *substring of objectId* (a `Pot`
target also counts a `Potato`, `Knife` counts a `ButterKnife`), a sliced task's target becomes
`<object>Sliced`, and heated / cooled / cleaned are the environment wrapper's sets. Because the input is
the metadata of the final-state export, ALFRED's own code can score the same files.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

Meta = dict[str, Any]


@dataclass(frozen=True)
class Targets:
    """The goal's class names as ALFRED's task reads them (object already suffixed when sliced)."""

    object: str
    parent: str
    mrecep: str
    toggle: str

    @classmethod
    def from_pddl(cls, pddl: Any) -> Targets:
        """From PddlParams (or anything with its attributes)."""
        obj = pddl.object_target + ("Sliced" if pddl.object_sliced else "")
        return cls(obj, pddl.parent_target, pddl.mrecep_target, pddl.toggle_target)


@dataclass(frozen=True)
class WrapperSets:
    """The environment wrapper's heated / cooled / cleaned objectIds."""

    heated: frozenset[str] = frozenset()
    cooled: frozenset[str] = frozenset()
    cleaned: frozenset[str] = frozenset()


def named(meta: Meta, name: str, prop: str) -> list[dict]:
    """ALFRED's get_objects_with_name_and_prop: `name` is a substring of the objectId and `prop` holds."""
    return [o for o in meta["objects"] if name in o["objectId"] and o[prop]]


def _inside(obj: dict, rec: dict) -> bool:
    return rec["receptacleObjectIds"] is not None and obj["objectId"] in rec["receptacleObjectIds"]


def _sliced(t: Targets, pickupables: list[dict], cap: int = 1) -> tuple[int, int]:
    if "Sliced" not in t.object:
        return 0, 0
    return min(sum("Sliced" in p["objectId"] for p in pickupables), cap), cap


def goal_conditions(task_type: str, t: Targets, meta: Meta, sets: WrapperSets = WrapperSets()) -> tuple[int, int]:
    """(satisfied, total) goal conditions of a final state; success is satisfied == total."""
    fn = _TASKS.get(task_type)
    if fn is None:
        raise ValueError(f"unknown task_type {task_type!r}")
    return fn(t, meta, sets)


def _simple(t: Targets, meta: Meta, sets: WrapperSets) -> tuple[int, int]:
    recs, picks = named(meta, t.parent, "receptacle"), named(meta, t.object, "pickupable")
    s, ts = _sliced(t, picks)
    s += any(_inside(p, r) for p in picks for r in recs)
    return s, ts + 1


def _two(t: Targets, meta: Meta, sets: WrapperSets) -> tuple[int, int]:
    recs, picks = named(meta, t.parent, "receptacle"), named(meta, t.object, "pickupable")
    s, ts = _sliced(t, picks, cap=2)
    most = max((sum(_inside(p, r) for p in picks) for r in recs), default=0)
    return s + min(most, 2), ts + 2


def _look(t: Targets, meta: Meta, sets: WrapperSets) -> tuple[int, int]:
    lamps, picks = named(meta, t.toggle, "toggleable"), named(meta, t.object, "pickupable")
    s, ts = _sliced(t, picks)
    inv = meta["inventoryObjects"]
    s += bool(inv) and inv[0]["objectId"] in {p["objectId"] for p in picks}
    s += any(lamp["isToggled"] and lamp["visible"] for lamp in lamps)
    return s, ts + 2


def _state_and_place(which: str):
    def fn(t: Targets, meta: Meta, sets: WrapperSets) -> tuple[int, int]:
        recs, picks = named(meta, t.parent, "receptacle"), named(meta, t.object, "pickupable")
        s, ts = _sliced(t, picks)
        changed = getattr(sets, which)
        in_place = {p["objectId"] for p in picks for r in recs if _inside(p, r)}
        done = {p["objectId"] for p in picks if p["objectId"] in changed}
        s += bool(in_place) + bool(done) + bool(in_place & done)
        return s, ts + 3
    return fn


def _movable(t: Targets, meta: Meta, sets: WrapperSets) -> tuple[int, int]:
    recs, picks = named(meta, t.parent, "receptacle"), named(meta, t.object, "pickupable")
    movables = named(meta, t.mrecep, "pickupable")
    s, ts = _sliced(t, picks)
    s += any(_inside(p, m) for p in picks for m in movables)
    s += any(_inside(m, r) for m in movables for r in recs)
    rec_ids = {r["objectId"] for r in recs}
    s += any(m["parentReceptacles"] is not None and m["receptacleObjectIds"] is not None
             and any(_inside(p, m) for p in picks) and bool(rec_ids & set(m["parentReceptacles"]))
             for m in movables)
    return s, ts + 3


_TASKS = {
    "pick_and_place_simple": _simple,
    "pick_two_obj_and_place": _two,
    "look_at_obj_in_light": _look,
    "pick_heat_then_place_in_recep": _state_and_place("heated"),
    "pick_cool_then_place_in_recep": _state_and_place("cooled"),
    "pick_clean_then_place_in_recep": _state_and_place("cleaned"),
    "pick_and_place_with_movable_recep": _movable,
}
