"""Templated instructions: a goal sentence and one step sentence per subgoal, three phrasings each.

The templates are written for this project (not taken from ALFRED's annotations); synonyms and
direction words vary between the three annotations of a trajectory so that a language model sees
paraphrases of one plan, as in the crowd-sourced originals.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from alfredmat.alfred.vocab import ARGUMENT_CLASSES, OPENABLE

SYNONYMS: dict[str, tuple[str, ...]] = {
    "CounterTop": ("counter", "countertop", "kitchen counter"), "DiningTable": ("table", "dining table"),
    "CoffeeTable": ("coffee table", "low table"), "SideTable": ("side table", "end table", "nightstand"),
    "SinkBasin": ("sink", "sink basin", "basin"), "StoveBurner": ("stove", "burner", "stove top"),
    "GarbageCan": ("trash can", "garbage bin", "bin"), "Fridge": ("fridge", "refrigerator"),
    "TVStand": ("tv stand", "television stand"), "ArmChair": ("armchair", "chair"), "Sofa": ("sofa", "couch"),
    "DeskLamp": ("desk lamp", "lamp"), "FloorLamp": ("floor lamp", "lamp", "tall lamp"),
    "RemoteControl": ("remote", "remote control"), "KeyChain": ("keys", "key chain"),
    "CellPhone": ("phone", "cell phone"), "CreditCard": ("credit card", "card"),
    "AlarmClock": ("alarm clock", "clock"), "DishSponge": ("sponge", "dish sponge"),
    "SaltShaker": ("salt shaker", "salt"), "PepperShaker": ("pepper shaker", "pepper"),
    "WineBottle": ("wine bottle", "bottle"), "SoapBottle": ("soap bottle", "soap dispenser"),
    "SoapBar": ("bar of soap", "soap"), "ToiletPaper": ("toilet paper", "roll of toilet paper"),
    "TissueBox": ("tissue box", "box of tissues"), "TowelHolder": ("towel rack", "towel holder"),
    "BaseballBat": ("bat", "baseball bat"), "BasketBall": ("basketball", "ball"),
    "TennisRacket": ("racket", "tennis racket"), "Laptop": ("laptop", "computer"), "Mug": ("mug", "cup"),
}
INSIDE = OPENABLE | {"SinkBasin", "GarbageCan", "Bowl", "Cup", "Mug", "Pot", "Pan"}
_BY_LOWER = {c.lower(): c for c in ARGUMENT_CLASSES if c}

TASK_TEMPLATES: dict[str, tuple[str, ...]] = {
    "pick_and_place_simple": ("Put {a} {obj} {on} the {parent}.", "Place {a} {obj} {on} the {parent}.",
                              "Move {a} {obj} to the {parent}."),
    "pick_two_obj_and_place": ("Put two {objs} {on} the {parent}.", "Place a pair of {objs} {on} the {parent}.",
                               "Move two {objs} to the {parent}."),
    "look_at_obj_in_light": ("Examine {a} {obj} under the {lamp}.", "Look at {a} {obj} in the light of the {lamp}.",
                             "Hold {a} {obj} up to the light of the {lamp}."),
    "pick_clean_then_place_in_recep": ("Put a clean {obj} {on} the {parent}.",
                                       "Rinse {a} {obj} and put it {on} the {parent}.",
                                       "Wash {a} {obj}, then place it {on} the {parent}."),
    "pick_heat_then_place_in_recep": ("Put a heated {obj} {on} the {parent}.",
                                      "Warm {a} {obj} in the microwave and put it {on} the {parent}.",
                                      "Cook {a} {obj}, then set it {on} the {parent}."),
    "pick_cool_then_place_in_recep": ("Put a chilled {obj} {on} the {parent}.",
                                      "Cool {a} {obj} in the fridge, then put it {on} the {parent}.",
                                      "Place a cold {obj} {on} the {parent}."),
    "pick_and_place_with_movable_recep": ("Put {a} {obj} in {am} {mrecep} {on} the {parent}.",
                                          "Move {am} {mrecep} with {a} {obj} in it to the {parent}.",
                                          "Place {am} {mrecep} holding {a} {obj} {on} the {parent}."),
}
STEP_TEMPLATES: dict[str, tuple[str, ...]] = {
    "GotoLocation": ("{turn} and walk to the {dest}.", "{turn}, then head to the {dest}.", "Go to the {dest}."),
    "PickupObject": ("Pick up the {obj} {from} the {recep}.", "Take the {obj} {from} the {recep}.",
                     "Grab the {obj}."),
    "PutObject": ("Put the {obj} {on} the {recep}.", "Place the {obj} {on} the {recep}.",
                  "Set the {obj} down {on} the {recep}."),
    "CleanObject": ("Rinse the {obj} in the sink.", "Wash the {obj} under the faucet and take it out.",
                    "Clean the {obj} in the sink."),
    "HeatObject": ("Heat the {obj} in the microwave.", "Warm up the {obj} in the microwave, then take it out.",
                   "Cook the {obj} in the microwave."),
    "CoolObject": ("Chill the {obj} in the fridge.", "Put the {obj} in the fridge to cool it, then take it out.",
                   "Cool the {obj} in the refrigerator."),
    "SliceObject": ("Slice the {obj} with the knife.", "Cut the {obj} into slices.",
                    "Use the knife to slice the {obj}."),
    "ToggleObject": ("Turn on the {lamp}.", "Switch on the {lamp}.", "Turn the {lamp} on."),
}


def words(rng: np.random.Generator, cls: str) -> str:
    """A name for a class: a synonym, or the CamelCase name split into lower-case words."""
    cls = _BY_LOWER.get(cls, cls)
    if cls.endswith("Sliced"):
        return f"slice of {words(rng, cls[:-6])}"
    options = SYNONYMS.get(cls) or (" ".join(re.findall(r"[A-Z][a-z]*|[a-z]+", cls)).lower(),)
    return options[int(rng.integers(len(options)))]


def article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _prep(cls: str) -> str:
    return "in" if _BY_LOWER.get(cls, cls) in INSIDE else "on"


def _turn(low: list[dict[str, Any]]) -> str:
    """Direction words from the first navigation actions of a GotoLocation."""
    acts = [a["discrete_action"]["action"] for a in low[:2]]
    if acts[:2] in (["RotateLeft_90", "RotateLeft_90"], ["RotateRight_90", "RotateRight_90"]):
        return "Turn around"
    return {"RotateLeft_90": "Turn left", "RotateRight_90": "Turn right"}.get(acts[0] if acts else "", "Go forward")


def task_desc(rng: np.random.Generator, params: dict[str, Any], variant: int) -> str:
    """The goal sentence of one annotation."""
    obj_cls = params["object_target"] + ("Sliced" if params["object_sliced"] else "")
    obj = words(rng, obj_cls)
    mrecep = words(rng, params["mrecep_target"]) if params["mrecep_target"] else ""
    fill = {"obj": obj, "a": article(obj), "objs": _plural(obj), "mrecep": mrecep, "am": article(mrecep),
            "parent": words(rng, params["parent_target"]) if params["parent_target"] else "",
            "on": _prep(params["parent_target"]),
            "lamp": words(rng, params["toggle_target"]) if params["toggle_target"] else ""}
    return TASK_TEMPLATES[params["task_type"]][variant % 3].format(**fill)


def _plural(word: str) -> str:
    if word.startswith("slice of "):
        return "slices of " + word[9:]
    return word + ("es" if word.endswith(("s", "sh", "ch", "x")) else "s")


def step_desc(rng: np.random.Generator, high: dict[str, Any], low: list[dict[str, Any]], variant: int) -> str:
    """The sentence of one subgoal; `low` holds that subgoal's low actions."""
    action, args = high["discrete_action"]["action"], high["discrete_action"]["args"]
    planner = high["planner_action"]
    fill: dict[str, str] = {}
    if action == "GotoLocation":
        fill = {"turn": _turn(low), "dest": words(rng, args[0])}
    elif action in ("PickupObject", "PutObject"):
        recep = planner["coordinateReceptacleObjectId"][0]
        fill = {"obj": words(rng, planner["coordinateObjectId"][0]), "recep": words(rng, recep),
                "on": _prep(recep), "from": "out of" if _prep(recep) == "in" else "from"}
    elif action == "ToggleObject":
        fill = {"lamp": words(rng, args[0])}
    else:
        fill = {"obj": words(rng, args[0])}
    return STEP_TEMPLATES[action][variant % 3].format(**fill)


def annotations(rng: np.random.Generator, params: dict[str, Any], high: list[dict[str, Any]],
                low: list[dict[str, Any]], count: int = 3) -> list[dict[str, Any]]:
    """`turk_annotations.anns`: `count` annotations, each a task_desc and one high_desc per non-End subgoal."""
    by_high: dict[int, list[dict[str, Any]]] = {}
    for a in low:
        by_high.setdefault(a["high_idx"], []).append(a)
    anns = []
    for k in range(count):
        shift = int(rng.integers(3))
        descs = [step_desc(rng, h, by_high.get(h["high_idx"], []), k + shift + i)
                 for i, h in enumerate(high) if h["discrete_action"]["action"] != "NoOp"]
        anns.append({"assignment_id": _assignment_id(rng), "high_descs": descs,
                     "task_desc": task_desc(rng, params, k + shift), "votes": [1, 1]})
    return anns


def _assignment_id(rng: np.random.Generator) -> str:
    alphabet = np.array(list("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"))
    return "A" + "".join(rng.choice(alphabet, 13)) + "_" + "".join(rng.choice(alphabet, 30))
