"""What the synthetic rooms are made of: receptacle shapes, room kinds and their object pools.

The numbers are invented (not measured from ALFRED's scenes): footprints and heights are chosen so
that a static receptacle, its contents and its attachments all fit in one 60° view from a lattice
pose in front of it, which is what makes every generated expert action valid by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

AGENT_Y = 0.900999  # init_action.y; the camera sits 0.675 m above it


@dataclass(frozen=True)
class RecepSpec:
    """The shape of one static receptacle class: footprint (m), pivot height, slot heights."""

    cls: str
    width: float
    depth: float
    pivot_y: float
    slot_ys: tuple[float, ...]
    wall: bool = True  # against a wall (else free-standing in the room)
    size: float = 0.3  # visual half-extent for masks (m)


SPECS: dict[str, RecepSpec] = {
    s.cls: s
    for s in (
        RecepSpec("CounterTop", 1.5, 0.6, 0.95, (0.96,), size=0.4),
        RecepSpec("Fridge", 0.75, 0.75, 0.85, (0.55, 0.9, 1.2), size=0.45),
        RecepSpec("Microwave", 0.5, 0.5, 0.95, (0.92,), size=0.22),
        RecepSpec("Sink", 0.75, 0.6, 0.9, (0.86,), size=0.25),
        RecepSpec("StoveBurner", 0.5, 0.5, 0.93, (0.96,), size=0.15),
        RecepSpec("Cabinet", 0.5, 0.5, 0.45, (0.35,), size=0.25),
        RecepSpec("Drawer", 0.5, 0.5, 0.7, (0.66,), size=0.2),
        RecepSpec("GarbageCan", 0.5, 0.5, 0.2, (0.25,), size=0.15),
        RecepSpec("DiningTable", 1.25, 0.75, 0.76, (0.78,), wall=False, size=0.5),
        RecepSpec("CoffeeTable", 1.0, 0.5, 0.45, (0.47,), wall=False, size=0.4),
        RecepSpec("SideTable", 0.5, 0.5, 0.66, (0.68,), size=0.25),
        RecepSpec("Sofa", 1.5, 0.75, 0.45, (0.5,), size=0.5),
        RecepSpec("ArmChair", 0.75, 0.75, 0.45, (0.5,), size=0.35),
        RecepSpec("TVStand", 1.0, 0.5, 0.5, (0.52,), size=0.35),
        RecepSpec("Shelf", 0.75, 0.5, 0.8, (0.55, 0.95), size=0.3),
        RecepSpec("Bed", 1.25, 1.25, 0.5, (0.56,), size=0.6),
        RecepSpec("Desk", 1.25, 0.6, 0.75, (0.77,), size=0.45),
        RecepSpec("Dresser", 1.0, 0.5, 0.85, (0.87,), size=0.4),
        RecepSpec("Toilet", 0.5, 0.75, 0.4, (0.45,), size=0.25),
        RecepSpec("TowelHolder", 0.5, 0.25, 1.05, (1.0,), size=0.15),
    )
}

# Non-receptacle statics that the tasks toggle, with their visual size.
FLOOR_LAMP = RecepSpec("FloorLamp", 0.5, 0.5, 0.9, (), size=0.2)
DESK_LAMP_SIZE = 0.12
FAUCET_SIZE = 0.06

SMALL_SIZE = 0.06
MEDIUM = frozenset({"Bread", "Lettuce", "Laptop", "Pillow", "Box", "Pan", "Pot", "Plate", "Kettle",
                    "BasketBall", "TennisRacket", "BaseballBat", "Bowl", "Towel", "Newspaper", "Book"})


def object_size(cls: str) -> float:
    """Visual half-extent (m) of a movable object, for its mask."""
    return 0.12 if cls in MEDIUM else SMALL_SIZE


@dataclass(frozen=True)
class RoomKind:
    """A kind of room: its floor-plan number base, static receptacles (with counts) and object pool."""

    name: str
    base: int
    statics: tuple[tuple[str, int], ...]
    pool: tuple[str, ...]
    lamp: str = ""  # "DeskLamp" (on a table-like receptacle), "FloorLamp", or none
    lamp_hosts: tuple[str, ...] = ()


KINDS: tuple[RoomKind, ...] = (
    RoomKind("kitchen", 1,
             (("CounterTop", 2), ("Fridge", 1), ("Microwave", 1), ("Sink", 1), ("StoveBurner", 2),
              ("Cabinet", 2), ("Drawer", 2), ("GarbageCan", 1), ("DiningTable", 1)),
             ("Apple", "Bread", "Egg", "Lettuce", "Potato", "Tomato", "Knife", "ButterKnife", "Fork",
              "Spoon", "Spatula", "Ladle", "Mug", "Cup", "Bowl", "Plate", "Pan", "Pot", "Kettle",
              "DishSponge", "SaltShaker", "PepperShaker", "WineBottle", "SoapBottle")),
    RoomKind("living", 201,
             (("Sofa", 1), ("ArmChair", 1), ("CoffeeTable", 1), ("SideTable", 2), ("TVStand", 1),
              ("Shelf", 1), ("Drawer", 1), ("GarbageCan", 1)),
             ("RemoteControl", "KeyChain", "CreditCard", "Newspaper", "Book", "Laptop", "Pillow", "Box",
              "Vase", "Statue", "Watch", "CellPhone", "TissueBox", "Bowl", "Plate", "Candle",
              "WateringCan"),
             lamp="FloorLamp"),
    RoomKind("bedroom", 301,
             (("Bed", 1), ("Desk", 1), ("Dresser", 1), ("SideTable", 1), ("Shelf", 1), ("Drawer", 2),
              ("GarbageCan", 1)),
             ("AlarmClock", "Book", "CD", "CellPhone", "CreditCard", "KeyChain", "Laptop", "Pen",
              "Pencil", "Pillow", "BaseballBat", "BasketBall", "TennisRacket", "Mug", "Bowl", "Watch"),
             lamp="DeskLamp", lamp_hosts=("Desk", "SideTable", "Dresser")),
    RoomKind("bathroom", 401,
             (("Toilet", 1), ("Sink", 1), ("CounterTop", 1), ("Cabinet", 2), ("Drawer", 1), ("Shelf", 1),
              ("GarbageCan", 1), ("TowelHolder", 1)),
             ("SoapBar", "SoapBottle", "Cloth", "DishSponge", "SprayBottle", "ToiletPaper", "Candle",
              "Towel", "TissueBox")),
)
