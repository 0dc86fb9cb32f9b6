"""A typed, validated reader of ALFRED's traj_data.json.

Every check that can reject a file lives here, so that preprocessing and evaluation agree on what
a readable trajectory is; a failure raises `TrajectoryError` with a one-line reason.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from alfredmat.alfred.geometry import Pose
from alfredmat.alfred.masks import MaskError, check_rle
from alfredmat.alfred.vocab import HIGH_ACTIONS, INTERACTIONS, LOW_ACTIONS, TASK_TYPES

_NUM = r"[+-]?\d+\.\d+"
_OBJECT_ID = re.compile(rf"^([A-Za-z]+)\|({_NUM})\|({_NUM})\|({_NUM})(?:\|([A-Za-z]+)(?:_(\d+))?)?$")


class TrajectoryError(ValueError):
    """A trajectory that cannot be read or is inconsistent; the message is the one-line reason."""


@dataclass(frozen=True)
class ObjectRef:
    """A parsed objectId: `Type|x|y|z` or a child/sliced `Type|x|y|z|ChildType[_k]`."""

    object_id: str
    object_type: str
    position: tuple[float, float, float]
    parent_type: str  # the first field (== object_type for plain ids)


def parse_object_id(object_id: str) -> ObjectRef:
    """Parse an objectId; raises TrajectoryError for a malformed one."""
    m = _OBJECT_ID.match(object_id) if isinstance(object_id, str) else None
    if not m:
        raise TrajectoryError(f"malformed objectId {object_id!r}")
    pos = (float(m.group(2)), float(m.group(3)), float(m.group(4)))
    return ObjectRef(object_id, m.group(5) or m.group(1), pos, m.group(1))


@dataclass(frozen=True)
class PddlParams:
    """The task's goal parameters (strings are '' when unused)."""

    object_target: str
    object_sliced: bool
    parent_target: str
    mrecep_target: str
    toggle_target: str


@dataclass(frozen=True)
class HighAction:
    """One high_pddl entry."""

    high_idx: int
    action: str
    args: tuple[str, ...]
    planner: dict[str, Any]

    @property
    def loc(self) -> tuple[int, int, int, int] | None:
        """GotoLocation's target pose in grid units (x, z, quarter turns, horizon), else None."""
        loc = self.planner.get("location") if self.action == "GotoLocation" else None
        if not loc:
            return None
        _, x, z, r, h = loc.split("|")
        return int(x), int(z), int(r) % 4, int(h)


@dataclass(frozen=True)
class LowAction:
    """One plan.low_actions entry; interactions carry their target ids and mask runs."""

    high_idx: int
    action: str
    object_id: str | None = None
    receptacle_id: str | None = None
    mask: list | None = None

    @property
    def target_id(self) -> str | None:
        """The object acted upon: the receptacle for PutObject, else the objectId."""
        return self.receptacle_id if self.action == "PutObject" else self.object_id


@dataclass(frozen=True)
class Annotation:
    """One turk annotation: the goal sentence and the step sentences."""

    task_desc: str
    high_descs: tuple[str, ...]


@dataclass(frozen=True)
class PosedObject:
    """An entry of scene.object_poses (pickupable objects at scene set-up)."""

    name: str
    object_type: str
    position: tuple[float, float, float]


@dataclass
class Trajectory:
    """A validated traj_data.json. Test-split files have no plan: `has_plan` is False there."""

    path: str
    task_id: str
    scene_num: int
    annotations: list[Annotation]
    has_plan: bool = False
    task_type: str = ""
    pddl: PddlParams | None = None
    init_pose: Pose | None = None
    agent_y: float = 0.0
    object_poses: list[PosedObject] = field(default_factory=list)
    object_toggles: list[tuple[str, bool]] = field(default_factory=list)
    dirty_and_empty: bool = False
    high: list[HighAction] = field(default_factory=list)
    low: list[LowAction] = field(default_factory=list)

    @property
    def camera_height(self) -> float:
        """The camera's height above the floor (agent height + 0.675 m)."""
        return self.agent_y + 0.675


# --- field access with typed errors --------------------------------------------------------------
def _get(d: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(d, dict):
        raise TrajectoryError(f"{where} is not an object")
    if key not in d:
        raise TrajectoryError(f"missing key {where}.{key}")
    v = d[key]
    ok = isinstance(v, kind) and not (isinstance(v, bool) and bool not in _as_tuple(kind))
    if not ok:
        raise TrajectoryError(f"{where}.{key} has type {type(v).__name__}, expected {_names(kind)}")
    if isinstance(v, float) and not math.isfinite(v):
        raise TrajectoryError(f"{where}.{key} is not a finite number")
    return v


def _as_tuple(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)


def _names(kind: type | tuple[type, ...]) -> str:
    return "/".join(k.__name__ for k in _as_tuple(kind))


_NUMBER = (int, float)


def _position(d: Any, where: str) -> tuple[float, float, float]:
    return tuple(float(_get(d, k, _NUMBER, where)) for k in ("x", "y", "z"))  # type: ignore[return-value]


def load_json(path: Path) -> Any:
    """Read a JSON file, turning every decoding failure into a one-line TrajectoryError."""
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise TrajectoryError(f"cannot read file: {e.strerror or e}") from None
    if not raw.strip():
        raise TrajectoryError("empty file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"invalid UTF-8 at byte {e.start}") from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise TrajectoryError(f"broken JSON: {e.msg} at line {e.lineno} column {e.colno}") from None


def _reject_constant(name: str) -> Any:
    raise TrajectoryError(f"non-finite number {name} in JSON")


# --- sections -------------------------------------------------------------------------------------
def _annotations(d: dict) -> list[Annotation]:
    anns = _get(_get(d, "turk_annotations", dict, "traj"), "anns", list, "turk_annotations")
    out = []
    for i, a in enumerate(anns):
        where = f"turk_annotations.anns[{i}]"
        descs = _get(a, "high_descs", list, where)
        if not all(isinstance(s, str) for s in descs):
            raise TrajectoryError(f"{where}.high_descs holds a non-string")
        out.append(Annotation(_get(a, "task_desc", str, where), tuple(descs)))
    return out


def _pddl(d: dict) -> PddlParams:
    p = _get(d, "pddl_params", dict, "traj")
    s = {k: _get(p, k, str, "pddl_params") for k in ("object_target", "parent_target", "mrecep_target",
                                                     "toggle_target")}
    return PddlParams(object_sliced=bool(_get(p, "object_sliced", (bool, int), "pddl_params")), **s)


def _init_pose(scene: dict) -> tuple[Pose, float]:
    ia = _get(scene, "init_action", dict, "scene")
    x, y, z = (float(_get(ia, k, _NUMBER, "scene.init_action")) for k in ("x", "y", "z"))
    rot = float(_get(ia, "rotation", _NUMBER, "scene.init_action"))
    hor = float(_get(ia, "horizon", _NUMBER, "scene.init_action"))
    if rot % 90 or hor % 15:
        raise TrajectoryError(f"init_action rotation {rot} / horizon {hor} off the action lattice")
    return Pose(round(x / 0.25) * 0.25, round(z / 0.25) * 0.25, int(rot) % 360, int(hor)), y


def _object_poses(scene: dict) -> list[PosedObject]:
    out = []
    for i, op in enumerate(_get(scene, "object_poses", list, "scene")):
        where = f"scene.object_poses[{i}]"
        name = _get(op, "objectName", str, where)
        out.append(PosedObject(name, name.split("_")[0], _position(_get(op, "position", dict, where), where)))
    return out


def _high(plan: dict) -> list[HighAction]:
    out = []
    for i, h in enumerate(_get(plan, "high_pddl", list, "plan")):
        where = f"plan.high_pddl[{i}]"
        da = _get(h, "discrete_action", dict, where)
        action = _get(da, "action", str, where + ".discrete_action")
        if action not in HIGH_ACTIONS:
            raise TrajectoryError(f"unknown high-level action {action!r} in {where}")
        args = tuple(str(a) for a in _get(da, "args", list, where + ".discrete_action"))
        planner = _get(h, "planner_action", dict, where)
        ha = HighAction(_get(h, "high_idx", int, where), action, args, planner)
        if action == "GotoLocation":
            _check_loc(planner, where)
        out.append(ha)
    return out


def _check_loc(planner: dict, where: str) -> None:
    loc = _get(planner, "location", str, where + ".planner_action")
    parts = loc.split("|")
    if len(parts) != 5 or parts[0] != "loc" or not all(re.fullmatch(r"-?\d+", p) for p in parts[1:]):
        raise TrajectoryError(f"malformed location {loc!r} in {where}")


def _low(plan: dict) -> list[LowAction]:
    out = []
    for i, la in enumerate(_get(plan, "low_actions", list, "plan")):
        where = f"plan.low_actions[{i}]"
        da = _get(la, "discrete_action", dict, where)
        action = _get(da, "action", str, where + ".discrete_action")
        if action not in LOW_ACTIONS:
            raise TrajectoryError(f"unknown action {action!r} in {where}")
        hi = _get(la, "high_idx", int, where)
        if action not in INTERACTIONS:
            out.append(LowAction(hi, action))
            continue
        out.append(_interaction(la, da, action, hi, where))
    return out


def _interaction(la: dict, da: dict, action: str, hi: int, where: str) -> LowAction:
    api = _get(la, "api_action", dict, where)
    oid = _get(api, "objectId", str, where + ".api_action")
    parse_object_id(oid)
    rid = None
    if action == "PutObject":
        rid = _get(api, "receptacleObjectId", str, where + ".api_action")
        parse_object_id(rid)
    mask = _get(_get(da, "args", dict, where + ".discrete_action"), "mask", list, where + ".discrete_action.args")
    try:
        check_rle(mask)
    except MaskError as e:
        raise TrajectoryError(f"{where}: {e}") from None
    return LowAction(hi, action, oid, rid, mask)


def _check_consistency(t: Trajectory) -> None:
    n_high = len(t.high)
    for i, la in enumerate(t.low):
        if not 0 <= la.high_idx < n_high:
            raise TrajectoryError(f"plan.low_actions[{i}].high_idx {la.high_idx} outside high_pddl")
    for op in t.object_poses:
        if not all(math.isfinite(v) for v in op.position):
            raise TrajectoryError(f"object pose {op.name} has a non-finite position")


# --- entry points ---------------------------------------------------------------------------------
def parse_trajectory(d: Any, path: str = "<memory>") -> Trajectory:
    """Validate a decoded traj_data.json; raises TrajectoryError with the first problem found."""
    if not isinstance(d, dict):
        raise TrajectoryError("top level is not an object")
    task_id = _get(d, "task_id", str, "traj")
    scene = _get(d, "scene", dict, "traj")
    scene_num = _get(scene, "scene_num", int, "scene")
    t = Trajectory(path=path, task_id=task_id, scene_num=scene_num, annotations=_annotations(d))
    if "plan" not in d:
        return t
    t.has_plan = True
    t.task_type = _get(d, "task_type", str, "traj")
    if t.task_type not in TASK_TYPES:
        raise TrajectoryError(f"unknown task_type {t.task_type!r}")
    t.pddl = _pddl(d)
    t.init_pose, t.agent_y = _init_pose(scene)
    t.object_poses = _object_poses(scene)
    t.object_toggles = [(str(_get(o, "objectType", str, "scene.object_toggles")),
                         bool(_get(o, "isOn", (bool, int), "scene.object_toggles")))
                        for o in _get(scene, "object_toggles", list, "scene")] if "object_toggles" in scene else []
    t.dirty_and_empty = bool(scene.get("dirty_and_empty", False))
    plan = _get(d, "plan", dict, "traj")
    t.high, t.low = _high(plan), _low(plan)
    _check_consistency(t)
    return t


def read_trajectory(path: str | Path) -> Trajectory:
    """Read and validate one traj_data.json file."""
    return parse_trajectory(load_json(Path(path)), str(path))
