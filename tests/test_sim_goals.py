"""ALFRED's goal conditions on hand-written metadata: substring matching, sliced variants, caps."""

from __future__ import annotations

from types import SimpleNamespace

from alfredmat.sim.goals import Targets, WrapperSets, goal_conditions


def _obj(oid: str, pickupable: bool = True, receptacle: bool = False, contents: list[str] | None = None,
         parent: str | None = None, toggled: bool = False, visible: bool = False, toggleable: bool = False) -> dict:
    return {"objectId": oid, "pickupable": pickupable, "receptacle": receptacle, "toggleable": toggleable,
            "receptacleObjectIds": contents if receptacle else None,
            "parentReceptacles": [parent] if parent else None, "isToggled": toggled, "visible": visible}


def _meta(*objs: dict, held: str | None = None) -> dict:
    return {"objects": list(objs), "inventoryObjects": [{"objectId": held}] if held else []}


def _t(obj: str, parent: str = "", mrecep: str = "", toggle: str = "", sliced: bool = False) -> Targets:
    return Targets.from_pddl(SimpleNamespace(object_target=obj, object_sliced=sliced, parent_target=parent,
                                             mrecep_target=mrecep, toggle_target=toggle))


POTATO = "Potato|+01.00|+00.90|+01.00"
SINK = "Sink|+01.00|+00.80|+01.00|SinkBasin"


def test_pot_target_counts_a_potato():
    """ALFRED matches by objectId substring: a `Pot` goal is met by a Potato in the sink."""
    meta = _meta(_obj(POTATO, parent=SINK), _obj(SINK, pickupable=False, receptacle=True, contents=[POTATO]))
    assert goal_conditions("pick_and_place_simple", _t("Pot", "SinkBasin"), meta) == (1, 1)
    assert goal_conditions("pick_and_place_simple", _t("Pot", "Sink"), meta) == (1, 1)
    assert goal_conditions("pick_and_place_simple", _t("Mug", "SinkBasin"), meta) == (0, 1)


def test_sliced_target_needs_pieces():
    piece = POTATO + "|PotatoSliced_1"
    whole = _meta(_obj(POTATO, parent=SINK), _obj(SINK, pickupable=False, receptacle=True, contents=[POTATO]))
    assert goal_conditions("pick_and_place_simple", _t("Potato", "SinkBasin", sliced=True), whole) == (0, 2)
    sliced = _meta(_obj(piece, parent=SINK), _obj(SINK, pickupable=False, receptacle=True, contents=[piece]))
    assert goal_conditions("pick_and_place_simple", _t("Potato", "SinkBasin", sliced=True), sliced) == (2, 2)
    lying = _meta(_obj(piece), _obj(SINK, pickupable=False, receptacle=True, contents=[]))
    assert goal_conditions("pick_and_place_simple", _t("Potato", "SinkBasin", sliced=True), lying) == (1, 2)


def test_pick_two_counts_up_to_two_in_one_receptacle():
    a, b, c = (f"CD|+0{i}.00|+00.90|+01.00" for i in range(3))
    shelf1, shelf2 = "Shelf|+01.00|+01.00|+01.00", "Shelf|+02.00|+01.00|+01.00"
    split = _meta(_obj(a), _obj(b), _obj(shelf1, False, True, [a]), _obj(shelf2, False, True, [b]))
    assert goal_conditions("pick_two_obj_and_place", _t("CD", "Shelf"), split) == (1, 2)
    three = _meta(_obj(a), _obj(b), _obj(c), _obj(shelf1, False, True, [a, b, c]))
    assert goal_conditions("pick_two_obj_and_place", _t("CD", "Shelf"), three) == (2, 2)
    pieces = [POTATO + f"|PotatoSliced_{k}" for k in (1, 2, 3)]
    sl = _meta(*[_obj(p) for p in pieces], _obj(shelf1, False, True, pieces[:1]))
    assert goal_conditions("pick_two_obj_and_place", _t("Potato", "Shelf", sliced=True), sl) == (3, 4)


def test_look_at_needs_held_target_and_visible_lit_lamp():
    cd, lamp = "CD|+00.00|+00.90|+01.00", "DeskLamp|+01.00|+00.90|+01.00"
    on_hidden = _meta(_obj(cd), _obj(lamp, False, toggleable=True, toggled=True), held=cd)
    assert goal_conditions("look_at_obj_in_light", _t("CD", toggle="DeskLamp"), on_hidden) == (1, 2)
    ok = _meta(_obj(cd), _obj(lamp, False, toggleable=True, toggled=True, visible=True), held=cd)
    assert goal_conditions("look_at_obj_in_light", _t("CD", toggle="DeskLamp"), ok) == (2, 2)
    assert goal_conditions("look_at_obj_in_light", _t("CD", toggle="DeskLamp"), _meta(_obj(cd))) == (0, 2)


def test_heat_cool_clean_use_the_wrapper_sets():
    apple, table = "Apple|+00.00|+00.90|+01.00", "DiningTable|+01.00|+00.00|+01.00"
    placed = _meta(_obj(apple, parent=table), _obj(table, False, True, [apple]))
    for task, which in [("pick_heat_then_place_in_recep", "heated"), ("pick_cool_then_place_in_recep", "cooled"),
                        ("pick_clean_then_place_in_recep", "cleaned")]:
        assert goal_conditions(task, _t("Apple", "DiningTable"), placed) == (1, 3)
        sets = WrapperSets(**{which: frozenset({apple})})
        assert goal_conditions(task, _t("Apple", "DiningTable"), placed, sets) == (3, 3)
        loose = _meta(_obj(apple), _obj(table, False, True, []))
        assert goal_conditions(task, _t("Apple", "DiningTable"), loose, sets) == (1, 3)


def test_movable_receptacle_stack():
    pen, mug, desk = "Pen|+00.00|+00.90|+01.00", "Mug|+00.10|+00.90|+01.00", "Desk|+01.00|+00.00|+01.00"
    t = _t("Pen", "Desk", mrecep="Mug")
    stack = _meta(_obj(pen, parent=mug), _obj(mug, True, True, [pen], parent=desk), _obj(desk, False, True, [mug]))
    assert goal_conditions("pick_and_place_with_movable_recep", t, stack) == (3, 3)
    apart = _meta(_obj(pen, parent=desk), _obj(mug, True, True, [], parent=desk), _obj(desk, False, True, [mug, pen]))
    assert goal_conditions("pick_and_place_with_movable_recep", t, apart) == (1, 3)
    in_mug = _meta(_obj(pen, parent=mug), _obj(mug, True, True, [pen]), _obj(desk, False, True, []))
    assert goal_conditions("pick_and_place_with_movable_recep", t, in_mug) == (1, 3)
