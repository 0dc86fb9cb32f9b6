"""Procedural rooms: a rectangular floor, static receptacles against the walls or free-standing, the
reachable 0.25 m lattice left around them, and one interaction pose per static object.

Each static object gets its pose and its slots (where movable objects may rest) together, checked
against the camera, so that anything placed in a slot can be seen and reached from that pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from alfredmat.alfred.geometry import STEP_M, Pose
from alfredmat.synth.spec import DESK_LAMP_SIZE, FAUCET_SIZE, FLOOR_LAMP, SPECS, RecepSpec, RoomKind
from alfredmat.synth.views import best_horizon, visible

BODY_M = 0.2  # free space the agent needs around a lattice point
Lattice = frozenset[tuple[int, int]]


def fmt_id(cls: str, pos: np.ndarray, suffix: str = "") -> str:
    """An ALFRED objectId `Type|+x.xx|+y.yy|+z.zz` (plus `|Child` for child or sliced objects)."""
    body = "|".join(f"{float(v):+06.2f}" for v in pos)
    return f"{cls}|{body}" + (f"|{suffix}" if suffix else "")


@dataclass
class Static:
    """A static object of a room: a receptacle, a lamp or a faucet, with the pose to interact from."""

    object_id: str
    cls: str
    position: np.ndarray
    pose: Pose
    slots: list[np.ndarray] = field(default_factory=list)
    size: float = 0.3
    receptacle: bool = True
    attached: str = ""  # a SinkBasin's Faucet


@dataclass
class Room:
    """One synthetic scene: its floor plan number, reachable lattice (grid indices) and statics."""

    scene_num: int
    kind: RoomKind
    reachable: Lattice
    statics: list[Static]

    def of_class(self, cls: str) -> list[Static]:
        """The statics of a class, in generation order."""
        return [s for s in self.statics if s.cls == cls]

    def classes(self) -> set[str]:
        """Classes of the room's statics (with Sink for a SinkBasin)."""
        out = {s.cls for s in self.statics}
        return out | ({"Sink"} if "SinkBasin" in out else set())


@dataclass(frozen=True)
class Footprint:
    """A static's floor rectangle and the direction (unit x, z) its front faces."""

    spec: RecepSpec
    lo: np.ndarray
    hi: np.ndarray
    normal: tuple[int, int]

    @property
    def centre(self) -> np.ndarray:
        return (self.lo + self.hi) / 2

    def overlaps(self, other: Footprint, gap: float) -> bool:
        return bool(((self.lo - gap) < other.hi).all() and ((self.hi + gap) > other.lo).all())


def _wall_footprint(rng: np.random.Generator, spec: RecepSpec, lo: np.ndarray, hi: np.ndarray) -> Footprint:
    """A rectangle flush against a random wall (south, north, west, east), facing into the room."""
    wall = int(rng.integers(4))
    along, perp = (0, 1) if wall < 2 else (1, 0)  # axis the width runs along / the depth runs along
    ext = np.zeros(2)
    ext[along], ext[perp] = spec.width, spec.depth
    n_pos = int((hi[along] - lo[along] - spec.width) / STEP_M) + 1
    f_lo = np.zeros(2)
    f_lo[along] = lo[along] + STEP_M * int(rng.integers(0, max(1, n_pos)))
    at_low = wall % 2 == 0
    f_lo[perp] = lo[perp] if at_low else hi[perp] - ext[perp]
    normal = [0, 0]
    normal[perp] = 1 if at_low else -1
    return Footprint(spec, f_lo, f_lo + ext, (normal[0], normal[1]))


def _interior_footprint(rng: np.random.Generator, spec: RecepSpec, lo: np.ndarray, hi: np.ndarray) -> Footprint:
    """A free-standing rectangle with room to walk around it; its front side is drawn at random."""
    ext = np.array([spec.width, spec.depth])
    span = hi - lo - ext - 2 * 0.9
    if (span < 0).any():
        return Footprint(spec, lo, lo + ext, (0, 1))
    steps = np.floor(span / STEP_M).astype(int) + 1
    f_lo = lo + 0.9 + STEP_M * np.array([rng.integers(s) for s in steps])
    normal = [(0, 1), (0, -1), (1, 0), (-1, 0)][int(rng.integers(4))]
    return Footprint(spec, f_lo, f_lo + ext, normal)


def _place_footprints(rng: np.random.Generator, kind: RoomKind, lo: np.ndarray, hi: np.ndarray) -> list[Footprint] | None:
    """Rectangles for the kind's statics; None when a required one (the first of a class) finds no room."""
    wanted = [(SPECS[c], k) for c, n in kind.statics for k in range(n)]
    if kind.lamp == "FloorLamp":
        wanted.append((FLOOR_LAMP, 0))
    placed: list[Footprint] = []
    for spec, k in wanted:
        for _ in range(40):
            fp = (_wall_footprint if spec.wall else _interior_footprint)(rng, spec, lo, hi)
            gap = 0.02 if spec.wall else 0.8
            if all(not fp.overlaps(o, max(gap, 0.02 if o.spec.wall else 0.8)) for o in placed):
                placed.append(fp)
                break
        else:
            if k == 0:
                return None
    return placed


def _lattice(lo: np.ndarray, hi: np.ndarray, fps: list[Footprint]) -> Lattice:
    """Grid points free of walls and footprints, restricted to the largest 4-connected component."""
    i0, i1 = int(np.ceil((lo[0] + BODY_M) / STEP_M)), int(np.floor((hi[0] - BODY_M) / STEP_M))
    j0, j1 = int(np.ceil((lo[1] + BODY_M) / STEP_M)), int(np.floor((hi[1] - BODY_M) / STEP_M))
    free = set()
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            p = np.array([i, j]) * STEP_M
            if not any(((p > f.lo - BODY_M) & (p < f.hi + BODY_M)).all() for f in fps):
                free.add((i, j))
    best: set[tuple[int, int]] = set()
    seen: set[tuple[int, int]] = set()
    for start in sorted(free):
        if start in seen:
            continue
        comp, stack = {start}, [start]
        while stack:
            i, j = stack.pop()
            for n in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if n in free and n not in comp:
                    comp.add(n)
                    stack.append(n)
        seen |= comp
        if len(comp) > len(best):
            best = comp
    return frozenset(best)


ROTATION_OF_FACING = {(0, 1): 0, (1, 0): 90, (0, -1): 180, (-1, 0): 270}


def _frame(fp: Footprint) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Front normal, lateral axis, half depth and half width of a footprint (along its normal)."""
    n = np.array(fp.normal, dtype=np.float64)
    lat = np.array([n[1], -n[0]])
    half = (fp.hi - fp.lo) / 2
    return n, lat, float(abs(half @ n)), float(abs(half @ lat))


def _stand(fp: Footprint, reachable: Lattice) -> tuple[float, float, int] | None:
    """The lattice point in front of a footprint to interact from, and the rotation facing it."""
    n, lat, hd, _ = _frame(fp)
    best, best_score = None, 1e9
    for i, j in sorted(reachable):
        d = np.array([i, j]) * STEP_M - fp.centre
        t, u = float(d @ n) - hd, float(d @ lat)
        score = abs(t - 0.45) + abs(u)
        if 0.2 <= t <= 0.8 and abs(u) <= 0.3 and score < best_score:
            best, best_score = (i * STEP_M, j * STEP_M), score
    if best is None:
        return None
    return best[0], best[1], ROTATION_OF_FACING[(-fp.normal[0], -fp.normal[1])]


def _slot_candidates(fp: Footprint) -> np.ndarray:
    """Candidate resting points (N, 3) on or in a receptacle, in its front part."""
    n, lat, hd, hw = _frame(fp)
    front = fp.centre + n * hd
    lim = max(hw - 0.08, 0.0)
    count = min(5, int(2 * lim / 0.15) + 1)
    us = [round(float(u), 3) for u in np.linspace(-lim, lim, count)] if count > 1 else [0.0]
    ts = [t for t in (0.12, 0.28) if t <= 2 * hd - 0.08]
    pts = [np.array([p[0], y, p[1]]) for y in fp.spec.slot_ys for t in ts for u in us
           for p in [front - n * t + lat * u]]
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def _pivot(fp: Footprint) -> np.ndarray:
    """The static's objectId position (rounded as the id writes it)."""
    c = fp.centre
    return np.round(np.array([c[0], fp.spec.pivot_y, c[1]]), 2)


def _faucet(fp: Footprint) -> np.ndarray:
    """A sink's faucet: at the back edge, a little above the basin."""
    n, _, hd, _ = _frame(fp)
    p = fp.centre - n * (hd - 0.08)
    return np.round(np.array([p[0], fp.spec.pivot_y + 0.15, p[1]]), 2)


def _statics_of(fp: Footprint, reachable: Lattice) -> list[Static]:
    """The static objects a footprint makes (a SinkBasin comes with its Faucet); [] if unusable."""
    stand = _stand(fp, reachable)
    if stand is None:
        return []
    x, z, rot = stand
    pivot = _pivot(fp)
    must = [pivot] + ([_faucet(fp)] if fp.spec.cls == "Sink" else [])
    cands = _slot_candidates(fp)
    h, ok = best_horizon(x, z, rot, np.array(must), cands)
    pose = Pose(x, z, rot, h)
    if h == -999 or (fp.spec.slot_ys and ok.sum() < 2):
        return []
    slots = [c for c, k in zip(cands, ok) if k]
    if fp.spec.cls == "FloorLamp":
        return [Static(fmt_id("FloorLamp", pivot), "FloorLamp", pivot, pose, [], fp.spec.size, False)]
    if fp.spec.cls == "Sink":
        faucet = Static(fmt_id("Faucet", must[1]), "Faucet", must[1], pose, [], FAUCET_SIZE, False)
        basin = Static(fmt_id("Sink", pivot, "SinkBasin"), "SinkBasin", pivot, pose, slots, fp.spec.size,
                       attached=faucet.object_id)
        return [basin, faucet]
    return [Static(fmt_id(fp.spec.cls, pivot), fp.spec.cls, pivot, pose, slots, fp.spec.size)]


def _add_desk_lamp(rng: np.random.Generator, kind: RoomKind, statics: list[Static]) -> bool:
    """Stand a DeskLamp on one slot of a table-like host; False when no host can show it."""
    hosts = [s for s in statics if s.cls in kind.lamp_hosts and len(s.slots) >= 3]
    for k in rng.permutation(len(hosts)):
        host = hosts[int(k)]
        pos = np.round(host.slots[0] + np.array([0.0, 0.15, 0.0]), 2)
        if visible(host.pose, pos).all():
            host.slots = host.slots[1:]
            statics.append(Static(fmt_id("DeskLamp", pos), "DeskLamp", pos, host.pose, [], DESK_LAMP_SIZE, False))
            return True
    return False


def _try_room(rng: np.random.Generator, kind: RoomKind, scene_num: int) -> Room | None:
    """One attempt at a room of a kind; None if something required did not fit."""
    size = STEP_M * np.array([rng.integers(18, 27), rng.integers(16, 25)])
    lo = STEP_M * np.array([rng.integers(-12, 13), rng.integers(-12, 13)]) - size / 2
    fps = _place_footprints(rng, kind, lo, lo + size)
    if fps is None:
        return None
    reachable = _lattice(lo, lo + size, fps)
    statics = [s for fp in fps for s in _statics_of(fp, reachable)]
    if kind.lamp == "DeskLamp" and not _add_desk_lamp(rng, kind, statics):
        return None
    have = {s.cls for s in statics} | ({"Sink"} if any(s.cls == "SinkBasin" for s in statics) else set())
    needed = {c for c, _ in kind.statics} | ({kind.lamp} if kind.lamp else set())
    if not needed <= have or len(reachable) < 40:
        return None
    return Room(scene_num, kind, reachable, statics)


def generate_room(rng: np.random.Generator, kind: RoomKind, scene_num: int) -> Room:
    """A room of the given kind; retries the random layout until every required static fits."""
    for _ in range(200):
        room = _try_room(rng, kind, scene_num)
        if room is not None:
            return room
    raise RuntimeError(f"could not lay out a {kind.name} room (scene {scene_num})")
