"""Vocabularies and THOR/ALFRED rules that the rest of the toolkit shares.

The class names and rule tables are facts from ALFRED's release (gen/constants.py) and AI2-THOR's
object metadata; they are written here once so that preprocessing, the model and the symbolic world
all index classes the same way.
"""

from __future__ import annotations

# --- subgoal types -------------------------------------------------------------------------------
INTERACTIONS: tuple[str, ...] = (
    "PickupObject",
    "PutObject",
    "OpenObject",
    "CloseObject",
    "ToggleObjectOn",
    "ToggleObjectOff",
    "SliceObject",
)
STOP = "Stop"
SUBGOAL_TYPES: tuple[str, ...] = INTERACTIONS + (STOP,)
TYPE_INDEX: dict[str, int] = {t: i for i, t in enumerate(SUBGOAL_TYPES)}

NAVIGATION_ACTIONS: tuple[str, ...] = (
    "MoveAhead_25",
    "RotateLeft_90",
    "RotateRight_90",
    "LookUp_15",
    "LookDown_15",
)
LOW_ACTIONS: tuple[str, ...] = NAVIGATION_ACTIONS + INTERACTIONS

TASK_TYPES: tuple[str, ...] = (
    "pick_and_place_simple",
    "pick_two_obj_and_place",
    "look_at_obj_in_light",
    "pick_clean_then_place_in_recep",
    "pick_heat_then_place_in_recep",
    "pick_cool_then_place_in_recep",
    "pick_and_place_with_movable_recep",
)

HIGH_ACTIONS: tuple[str, ...] = (
    "GotoLocation",
    "PickupObject",
    "PutObject",
    "CleanObject",
    "HeatObject",
    "CoolObject",
    "SliceObject",
    "ToggleObject",
    "NoOp",
)

# --- object classes ------------------------------------------------------------------------------
# ALFRED's object list, in its order (HLSM indexes argument classes in this order, after "none").
ALFRED_OBJECTS: tuple[str, ...] = tuple(
    """AlarmClock Apple ArmChair BaseballBat BasketBall Bathtub BathtubBasin Bed Blinds Book Boots Bowl
    Box Bread ButterKnife Cabinet Candle Cart CD CellPhone Chair Cloth CoffeeMachine CounterTop
    CreditCard Cup Curtains Desk DeskLamp DishSponge Drawer Dresser Egg FloorLamp Footstool Fork Fridge
    GarbageCan Glassbottle HandTowel HandTowelHolder HousePlant Kettle KeyChain Knife Ladle Laptop
    LaundryHamper LaundryHamperLid Lettuce LightSwitch Microwave Mirror Mug Newspaper Ottoman Painting
    Pan PaperTowel PaperTowelRoll Pen Pencil PepperShaker Pillow Plate Plunger Poster Pot Potato
    RemoteControl Safe SaltShaker ScrubBrush Shelf ShowerDoor ShowerGlass Sink SinkBasin SoapBar
    SoapBottle Sofa Spatula Spoon SprayBottle Statue StoveBurner StoveKnob DiningTable CoffeeTable
    SideTable TeddyBear Television TennisRacket TissueBox Toaster Toilet ToiletPaper ToiletPaperHanger
    ToiletPaperRoll Tomato Towel TowelHolder TVStand Vase Watch WateringCan Window WineBottle""".split()
)
SLICED_CLASSES: tuple[str, ...] = ("AppleSliced", "BreadSliced", "LettuceSliced", "PotatoSliced", "TomatoSliced")
# Classes that occur in scenes (gen/layouts/*-objects.json) or as interaction targets but are not in
# ALFRED's object list: child objects and a few scene-only types.
EXTRA_CLASSES: tuple[str, ...] = ("Faucet", "Lamp", "ShowerCurtain", "ShowerHead")

NONE_CLASS = ""
ARGUMENT_CLASSES: tuple[str, ...] = (NONE_CLASS,) + ALFRED_OBJECTS + SLICED_CLASSES + EXTRA_CLASSES
CLASS_INDEX: dict[str, int] = {c: i for i, c in enumerate(ARGUMENT_CLASSES)}
NUM_CLASSES = len(ARGUMENT_CLASSES)

SLICED_PARENT: dict[str, str] = {s: s[: -len("Sliced")] for s in SLICED_CLASSES}

# --- affordances ---------------------------------------------------------------------------------
OPENABLE = frozenset({"Fridge", "Cabinet", "Microwave", "Drawer", "Safe", "Box"})
MOVABLE_RECEPTACLES = frozenset({"Bowl", "Box", "Cup", "Mug", "Plate", "Pan", "Pot"})
TOGGLEABLE = frozenset({"DeskLamp", "FloorLamp", "Faucet", "Microwave", "CoffeeMachine", "Toaster",
                        "StoveKnob", "LightSwitch", "Television", "Laptop", "Lamp"})
GOAL_TOGGLEABLE = frozenset({"DeskLamp", "FloorLamp"})
SLICEABLE = frozenset({"Apple", "Bread", "Egg", "Lettuce", "Potato", "Tomato"})
KNIVES = frozenset({"Knife", "ButterKnife"})
HEATABLE = frozenset({"Apple", "AppleSliced", "Bread", "BreadSliced", "Cup", "Egg", "Mug", "Plate",
                      "Potato", "PotatoSliced", "Tomato", "TomatoSliced"})
COOLABLE = HEATABLE | frozenset({"Bowl", "Lettuce", "LettuceSliced", "Pan", "Pot", "WineBottle"})
CLEANABLE = frozenset({"Apple", "AppleSliced", "Bowl", "ButterKnife", "Cloth", "Cup", "DishSponge", "Egg",
                       "Fork", "Kettle", "Knife", "Ladle", "Lettuce", "LettuceSliced", "Mug", "Pan", "Plate",
                       "Pot", "Potato", "PotatoSliced", "SoapBar", "Spatula", "Spoon", "Tomato",
                       "TomatoSliced"})
PICKUPABLE = frozenset(
    """AlarmClock Apple AppleSliced BaseballBat BasketBall Book Boots Bowl Box Bread BreadSliced
    ButterKnife Candle CD CellPhone Cloth CreditCard Cup DishSponge Egg Footstool Fork Glassbottle
    HandTowel Kettle KeyChain Knife Ladle Laptop Lettuce LettuceSliced Mug Newspaper Pan PaperTowel
    PaperTowelRoll Pen Pencil PepperShaker Pillow Plate Plunger Pot Potato PotatoSliced RemoteControl
    SaltShaker ScrubBrush SoapBar SoapBottle Spatula Spoon SprayBottle Statue TeddyBear TennisRacket
    TissueBox ToiletPaper ToiletPaperRoll Tomato TomatoSliced Towel Vase Watch WateringCan
    WineBottle""".split()
)

# --- receptacle compatibility (ALFRED's VAL_RECEPTACLE_OBJECTS, composed from shared groups) -------
_PRODUCE = {"Apple", "AppleSliced", "Egg", "Lettuce", "LettuceSliced", "Potato", "PotatoSliced",
            "Tomato", "TomatoSliced"}
_UTENSILS = {"ButterKnife", "Fork", "Knife", "Ladle", "Spatula", "Spoon"}
_COOKWARE_CONTENTS = _PRODUCE | _UTENSILS | {"DishSponge"}
_SMALL_THINGS = {"Candle", "CD", "CellPhone", "Cloth", "CreditCard", "DishSponge", "KeyChain", "Mug",
                 "PaperTowel", "Pen", "Pencil", "Watch"}
_SEAT = {"BasketBall", "Book", "Box", "CellPhone", "Cloth", "CreditCard", "KeyChain", "Laptop",
         "Newspaper", "Pillow", "RemoteControl"}
_DESK = {"AlarmClock", "BasketBall", "Book", "Bowl", "Box", "Candle", "CD", "CellPhone", "Cloth",
         "CreditCard", "Cup", "Glassbottle", "KeyChain", "Laptop", "Mug", "Newspaper", "Pen", "Pencil",
         "Plate", "RemoteControl", "SprayBottle", "Statue", "TennisRacket", "TissueBox", "ToiletPaper",
         "ToiletPaperRoll", "Vase", "Watch", "WateringCan", "WineBottle"}
_TABLE = {"AlarmClock", "Apple", "AppleSliced", "BaseballBat", "BasketBall", "Book", "Bowl", "Box",
          "Bread", "BreadSliced", "ButterKnife", "Candle", "CD", "CellPhone", "Cloth", "CreditCard", "Cup",
          "DishSponge", "Glassbottle", "Egg", "Fork", "Kettle", "KeyChain", "Knife", "Ladle", "Laptop",
          "Lettuce", "LettuceSliced", "Mug", "Newspaper", "Pan", "PaperTowel", "Pen", "Pencil",
          "PepperShaker", "Plate", "Pot", "Potato", "PotatoSliced", "RemoteControl", "SaltShaker",
          "SoapBar", "SoapBottle", "Spatula", "Spoon", "SprayBottle", "Statue", "TennisRacket",
          "TissueBox", "ToiletPaper", "ToiletPaperRoll", "Tomato", "TomatoSliced", "Vase", "Watch",
          "WateringCan", "WineBottle", "HandTowel"}
_CHILLED = {"Apple", "AppleSliced", "Bowl", "Bread", "BreadSliced", "Cup", "Egg", "Glassbottle", "Mug",
            "Plate", "Potato", "PotatoSliced", "Tomato", "TomatoSliced"}

RECEPTACLE_ACCEPTS: dict[str, frozenset[str]] = {
    k: frozenset(v)
    for k, v in {
        "Pot": _COOKWARE_CONTENTS,
        "Pan": _COOKWARE_CONTENTS,
        "Bowl": _COOKWARE_CONTENTS | _SMALL_THINGS | {"RemoteControl"},
        "Plate": _COOKWARE_CONTENTS | _SMALL_THINGS | {"AlarmClock", "Book", "Glassbottle", "TissueBox"},
        "CoffeeMachine": {"Mug"},
        "Microwave": _CHILLED,
        "StoveBurner": {"Kettle", "Pan", "Pot"},
        "Fridge": _CHILLED | {"Lettuce", "LettuceSliced", "Pan", "Pot", "WineBottle"},
        "Mug": {"ButterKnife", "Fork", "Knife", "Pen", "Pencil", "Spoon", "KeyChain", "Watch"},
        "Cup": {"ButterKnife", "Fork", "Spoon"},
        "Sofa": _SEAT,
        "ArmChair": _SEAT,
        "Ottoman": _SEAT,
        "Box": (_SMALL_THINGS - {"Mug"}) | {"AlarmClock", "Book", "Glassbottle", "Mug", "RemoteControl",
                                             "Statue", "TissueBox", "Vase"},
        "Dresser": _DESK,
        "Desk": _DESK | {"SoapBottle"},
        "LaundryHamper": {"Cloth"},
        "Bed": {"BaseballBat", "BasketBall", "Book", "CellPhone", "Laptop", "Newspaper", "Pillow",
                "TennisRacket"},
        "Toilet": {"Candle", "Cloth", "DishSponge", "Newspaper", "PaperTowel", "SoapBar", "SoapBottle",
                   "SprayBottle", "TissueBox", "ToiletPaper", "ToiletPaperRoll", "HandTowel"},
        "ToiletPaperHanger": {"ToiletPaper", "ToiletPaperRoll"},
        "TowelHolder": {"Towel"},
        "HandTowelHolder": {"HandTowel"},
        "Cart": {"Candle", "Cloth", "DishSponge", "Mug", "PaperTowel", "Plunger", "SoapBar", "SoapBottle",
                 "SprayBottle", "Statue", "TissueBox", "ToiletPaper", "ToiletPaperRoll", "Vase",
                 "HandTowel"},
        "BathtubBasin": {"Cloth", "DishSponge", "SoapBar", "HandTowel"},
        "SinkBasin": (_PRODUCE | _UTENSILS) | {"Bowl", "Cloth", "Cup", "DishSponge", "Glassbottle", "Kettle",
                                               "Mug", "Pan", "Plate", "Pot", "SoapBar", "HandTowel"},
        "Cabinet": {"Book", "Bowl", "Box", "Candle", "CD", "Cloth", "Cup", "DishSponge", "Glassbottle",
                    "Kettle", "Ladle", "Mug", "Newspaper", "Pan", "PepperShaker", "Plate", "Plunger", "Pot",
                    "SaltShaker", "SoapBar", "SoapBottle", "SprayBottle", "TissueBox", "ToiletPaper",
                    "ToiletPaperRoll", "Vase", "WateringCan", "WineBottle", "HandTowel"},
        "DiningTable": _TABLE,
        "CoffeeTable": _TABLE,
        "SideTable": _TABLE,
        "CounterTop": _TABLE,
        "Shelf": {"AlarmClock", "Book", "Bowl", "Box", "Candle", "CD", "CellPhone", "Cloth", "CreditCard",
                  "Cup", "DishSponge", "Glassbottle", "Kettle", "KeyChain", "Mug", "Newspaper", "PaperTowel",
                  "Pen", "Pencil", "PepperShaker", "Plate", "Pot", "RemoteControl", "SaltShaker", "SoapBar",
                  "SoapBottle", "SprayBottle", "Statue", "TissueBox", "ToiletPaper", "ToiletPaperRoll",
                  "Vase", "Watch", "WateringCan", "WineBottle", "HandTowel"},
        "Drawer": {"Book", "ButterKnife", "Candle", "CD", "CellPhone", "Cloth", "CreditCard", "DishSponge",
                   "Fork", "KeyChain", "Knife", "Ladle", "Newspaper", "Pen", "Pencil", "PepperShaker",
                   "RemoteControl", "SaltShaker", "SoapBar", "SoapBottle", "Spatula", "Spoon",
                   "SprayBottle", "TissueBox", "ToiletPaper", "ToiletPaperRoll", "Watch", "WateringCan",
                   "HandTowel"},
        "GarbageCan": {"Apple", "AppleSliced", "Bread", "BreadSliced", "CD", "Cloth", "DishSponge", "Egg",
                       "Lettuce", "LettuceSliced", "Newspaper", "PaperTowel", "Pen", "Pencil", "Potato",
                       "PotatoSliced", "SoapBar", "SoapBottle", "SprayBottle", "TissueBox", "ToiletPaper",
                       "ToiletPaperRoll", "Tomato", "TomatoSliced", "WineBottle", "HandTowel"},
        "Safe": {"CD", "CellPhone", "CreditCard", "KeyChain", "Statue", "Vase", "Watch"},
        "TVStand": {"TissueBox"},
        "Toaster": {"BreadSliced"},
    }.items()
}
RECEPTACLES = frozenset(RECEPTACLE_ACCEPTS)

# Affordance groups (HLSM's affordance map channels), by class.
AFFORDANCE_GROUPS: dict[str, frozenset[str]] = {
    "pickable": PICKUPABLE,
    "receptacle": RECEPTACLES,
    "togglable": TOGGLEABLE,
    "openable": OPENABLE,
}


class ClassAffordances:
    """THOR's per-class flags for anything with an `object_type` (scene objects, world objects)."""

    object_type: str

    @property
    def pickupable(self) -> bool:
        """Whether THOR lets the agent pick it up."""
        return self.object_type in PICKUPABLE

    @property
    def receptacle(self) -> bool:
        """Whether things can be put in or on it."""
        return self.object_type in RECEPTACLES

    @property
    def toggleable(self) -> bool:
        """Whether it can be switched on and off."""
        return self.object_type in TOGGLEABLE

    @property
    def sliceable(self) -> bool:
        """Whether a knife can slice it."""
        return self.object_type in SLICEABLE


def accepts(receptacle: str, obj: str) -> bool:
    """Whether ALFRED's rules let `obj` be put in or on `receptacle` (by class)."""
    return obj in RECEPTACLE_ACCEPTS.get(receptacle, frozenset())


def class_index(name: str) -> int:
    """Index of an argument class; raises KeyError with the unknown name."""
    try:
        return CLASS_INDEX[name]
    except KeyError:
        raise KeyError(f"unknown object class {name!r}") from None
