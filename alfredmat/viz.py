"""`alfredmat viz`: one episode as a video (one frame per low-level step) and a one-page summary.

Reading episodes.jsonl does not say why an episode failed; watching the agent does. The episode is
re-run deterministically with a `Recorder` (alfredmat/sim/recording.py) and checked against its line in
episodes.jsonl when there is one. The drawing below knows nothing of ALFRED: it draws cells, coloured
points, a path, an arrow and text with numpy and cv2 (the video, mp4v) and matplotlib (the summary).
"""

from __future__ import annotations

import colorsys
import textwrap
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from alfredmat.alfred.geometry import GRID_XZ
from alfredmat.alfred.vocab import CLASS_INDEX
from alfredmat.evaluate.config import default_out
from alfredmat.sim.recording import IssuedSubgoal, Recording, StepFrame
from alfredmat.viz_config import FPS, VizConfig  # defined there (no numpy, no cv2); imported from here too

SCALE = 8  # pixels per map cell: the 61 × 61 map is 488 px square
MAP_PX = GRID_XZ * SCALE
MARGIN, HEADER = 12, 36
PANEL_W = 500
WIDTH = MARGIN * 3 + MAP_PX + PANEL_W  # 1024
HEIGHT = HEADER + MAP_PX + MARGIN * 2  # 548
FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX (cv2 loads with the first frame drawn, not with this module)
SUBGOAL_ROWS = 14  # the subgoal list shows a window of this many around the current one

BG, FLOOR, FLOOR_SEEN = (24, 24, 28), (58, 58, 64), (150, 150, 156)
PATH, AGENT, HEADING, TARGET, MASK = (60, 170, 255), (255, 255, 255), (255, 60, 60), (255, 220, 0), (255, 0, 200)
OK, BAD, TEXT, DIM = (90, 220, 90), (255, 90, 90), (235, 235, 235), (150, 150, 150)
_BLANK = np.tile(np.array(BG, np.uint8), (HEIGHT, WIDTH, 1))  # each frame starts as a copy


def class_colour(name: str) -> tuple[int, int, int]:
    """A fixed RGB colour per class (golden-ratio hues over the class index), the same in every episode."""
    h = (CLASS_INDEX.get(name, sum(map(ord, name))) * 0.618034) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.75, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def _px(cx: float, cz: float) -> tuple[int, int]:
    """Map cell coordinates (x right, z up) to (col, row) pixels of the map image."""
    return int(round(cx * SCALE)), int(round((GRID_XZ - cz) * SCALE))


def _cells_small(flat: np.ndarray) -> np.ndarray:
    """Flat 2-D cells ix·61 + iz as a boolean [row, col] image of the map, row 0 at the top (z high)."""
    flat = np.asarray(flat, dtype=np.int64)
    flat = flat[flat >= 0]
    cells = np.zeros((GRID_XZ, GRID_XZ), bool)
    cells[GRID_XZ - 1 - flat % GRID_XZ, flat // GRID_XZ] = True
    return cells


def draw_map(floor_all: np.ndarray, frame: StepFrame, path: list[tuple[float, float]] | np.ndarray,
             sg: IssuedSubgoal | None, markers: list[tuple[str, tuple[float, float], bool]] = ()) -> np.ndarray:
    """The top-down map (RGB, MAP_PX square): floor plan, floor seen, mask, path, objects, target, agent.

    The cell layers are painted on the 61 × 61 image and scaled up (nearest), the rest drawn at full size."""
    import cv2

    small = np.empty((GRID_XZ, GRID_XZ, 3), np.uint8)
    small[:] = BG
    small[_cells_small(floor_all)] = FLOOR
    small[_cells_small(frame.floor_seen)] = FLOOR_SEEN
    if sg is not None and sg.mask_2d is not None and sg.mask_2d.max() > 0:
        a = (sg.mask_2d / sg.mask_2d.max()).T[::-1, :, None] * 0.7  # [ix, iz] -> [row, col]
        small = (small * (1 - a) + np.array(MASK, np.float32) * a).astype(np.uint8)
    img = cv2.resize(small, (MAP_PX, MAP_PX), interpolation=cv2.INTER_NEAREST)
    pts = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(pts) > 1:
        px = np.column_stack([pts[:, 0] * SCALE, (GRID_XZ - pts[:, 1]) * SCALE]).round().astype(np.int32)
        cv2.polylines(img, [px], False, PATH, 2, cv2.LINE_AA)
    for _, cls, cx, cz in frame.objects:
        cv2.circle(img, _px(cx, cz), 3, class_colour(cls), -1, cv2.LINE_AA)
    for label, (cx, cz), ok in markers:
        p = _px(cx, cz)
        cv2.circle(img, p, 6, OK if ok else BAD, 1, cv2.LINE_AA)
        cv2.putText(img, label, (p[0] + 6, p[1] - 4), FONT, 0.35, OK if ok else BAD, 1, cv2.LINE_AA)
    if sg is not None and sg.target_cell is not None:
        cv2.circle(img, _px(*sg.target_cell), 8, TARGET, 2, cv2.LINE_AA)
    cx, cz, yaw = frame.agent
    p = _px(cx, cz)
    tip = _px(cx + 1.6 * np.sin(np.radians(yaw)), cz + 1.6 * np.cos(np.radians(yaw)))
    cv2.circle(img, p, 5, AGENT, -1, cv2.LINE_AA)
    cv2.arrowedLine(img, p, tip, HEADING, 2, cv2.LINE_AA, tipLength=0.4)
    return img


def subgoal_line(sg: IssuedSubgoal, done: bool = True) -> str:
    """One subgoal as text: index, action, class, instance, outcome."""
    head = f"{sg.index + 1}. {sg.action} {sg.object_class}".rstrip()
    if sg.action == "Stop":
        return head
    inst = f" [{sg.object_id}]" if sg.object_id else ""
    if not done or sg.success is None:
        return f"{head}{inst} ..."
    return f"{head}{inst} " + ("ok" if sg.success else f"FAILED: {sg.reason}")


def _text(img: np.ndarray, s: str, xy: tuple[int, int], colour: tuple[int, int, int] = TEXT,
          size: float = 0.42) -> None:
    import cv2

    cv2.putText(img, s, xy, FONT, size, colour, 1, cv2.LINE_AA)


def draw_frame(rec: Recording, k: int, path: list[tuple[float, float]]) -> np.ndarray:
    """Frame k (RGB, HEIGHT × WIDTH): the map on the left, goal, counters and subgoals on the right."""
    f = rec.frames[k]
    sg = rec.subgoals[f.subgoal] if 0 <= f.subgoal < len(rec.subgoals) else None
    img = _BLANK.copy()
    img[HEADER:HEADER + MAP_PX, MARGIN:MARGIN + MAP_PX] = draw_map(rec.floor_all, f, path, sg)
    _text(img, f"{rec.task_id}  repeat {rec.repeat_idx}", (MARGIN, 24), DIM, 0.45)
    x, y = MARGIN * 2 + MAP_PX, HEADER
    for line in textwrap.wrap("Goal: " + rec.goal, 62)[:3]:
        _text(img, line, (x, y + 10))
        y += 18
    y += 8
    # a subgoal that fails before acting (no instance, no path) counts a failure without a step: after the
    # last step only the episode's record has it
    fails = max(f.failures, int(rec.record.get("failures", 0))) if k == len(rec.frames) - 1 else f.failures
    _text(img, f"step {f.step}   failures {fails}   held: {f.held or '-'}", (x, y + 10), TEXT, 0.5)
    y += 24
    act = f"{f.action}" + (f" {f.target}" if f.target else "")
    _text(img, ("FAILED " if f.failure else "") + act[:58] + (f": {f.failure}" if f.failure else ""), (x, y + 10),
          BAD if f.failure else DIM)
    y += 24
    _text(img, "now: " + ("opening spin" if sg is None else subgoal_line(sg, done=False))[:60], (x, y + 10), TARGET)
    y += 26
    n_rows, list_top = SUBGOAL_ROWS, y
    issued = rec.subgoals[:f.subgoal + 1]  # what the policy has answered so far, never the future
    for s in issued[max(len(issued) - n_rows, 0):]:
        done = s.index < f.subgoal or f.step >= _end_of(rec, s)
        colour = DIM if not done else (OK if s.success else BAD)
        _text(img, subgoal_line(s, done)[:64], (x, y + 10), colour, 0.38)
        y += 17
    _legend(img, sorted({c for _, c, _, _ in f.objects}), x, list_top + 17 * n_rows + 4)
    return img


def _legend(img: np.ndarray, classes: list[str], x: int, y: int) -> None:
    """Colour swatches of the observed classes, three columns, as many rows as fit."""
    import cv2

    col_w, row_h = PANEL_W // 3, 15
    rows = max((HEIGHT - MARGIN - y) // row_h, 0)
    for i, c in enumerate(classes[:rows * 3]):
        cx, cy = x + (i % 3) * col_w, y + (i // 3) * row_h
        cv2.rectangle(img, (cx, cy), (cx + 10, cy + 10), class_colour(c), -1)
        _text(img, c[:20], (cx + 14, cy + 9), DIM, 0.36)


def _end_of(rec: Recording, s: IssuedSubgoal) -> int:
    """The step count at which subgoal s ended: the next subgoal's issue, else the episode's end."""
    nxt = rec.subgoals[s.index + 1].issued_at if s.index + 1 < len(rec.subgoals) else rec.record.get("path_len", 0)
    return int(nxt)


def write_video(rec: Recording, path: Path, fps: int = FPS) -> int:
    """DIR/<task>_<repeat>.mp4, one frame per counted low-level step; returns the number of frames."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (WIDTH, HEIGHT))
    if not writer.isOpened():
        raise OSError(f"{path}: cv2.VideoWriter cannot write mp4v here")
    trail: list[tuple[float, float]] = []
    try:
        for k, f in enumerate(rec.frames):
            trail.append(f.agent[:2])
            writer.write(cv2.cvtColor(draw_frame(rec, k, trail), cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    return len(rec.frames)


def summary_lines(rec: Recording) -> list[str]:
    """The summary's text: the outcome, then every subgoal of the episode with its outcome."""
    r = rec.record
    gc, total = r.get("completed_goal_conditions", 0), r.get("total_goal_conditions", 0)
    lines = [f"Goal: {rec.goal}",
             f"{'SUCCESS' if r.get('success') else 'FAILURE'}: goal conditions met {gc} / {total}, missed {total - gc}",
             f"steps {r.get('path_len')} (expert {r.get('expert_len')}), failures {r.get('failures')}, "
             f"ended by {r.get('end_reason')}",
             f"subgoals ({len(rec.subgoals)}):"]
    return lines + [subgoal_line(s) for s in rec.subgoals]


def write_summary(rec: Recording, path: Path) -> list[str]:
    """DIR/<task>_<repeat>.png: the whole path on the final map, interaction sites numbered, the text."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    lines = summary_lines(rec)
    trail = [f.agent[:2] for f in rec.frames]
    markers = [(str(s.index + 1), s.target_cell, bool(s.success)) for s in rec.subgoals if s.target_cell is not None]
    last = rec.frames[-1] if rec.frames else None
    fig = plt.figure(figsize=(15, 8.5), dpi=100)
    ax = fig.add_axes((0.01, 0.16, 0.52, 0.79))
    ax.set_axis_off()
    if last is not None:
        ax.imshow(draw_map(rec.floor_all, last, trail, None, markers))
        classes = sorted({c for _, c, _, _ in last.objects})
        ax.legend(handles=[Patch(color=np.array(class_colour(c)) / 255, label=c) for c in classes], loc="upper left",
                  bbox_to_anchor=(0.0, 0.0), ncol=7, fontsize=6.5, frameon=False)
    ax.set_title(f"{rec.task_id}  repeat {rec.repeat_idx}   (path: blue; numbers: subgoal targets, green ok / red failed)",
                 fontsize=9)
    tx = fig.add_axes((0.55, 0.02, 0.44, 0.94))
    tx.set_axis_off()
    wrapped: list[tuple[str, str]] = []
    for i, line in enumerate(lines):
        colour = "black" if i < 4 else ("tab:red" if "FAILED" in line else "tab:green" if line.endswith(" ok") else "0.3")
        for j, part in enumerate(textwrap.wrap(line, 90) or [""]):
            wrapped.append(("    " * (j > 0) + part, colour))
    size = max(5.0, min(10.0, 640 / max(len(wrapped), 1)))
    for i, (part, colour) in enumerate(wrapped):
        tx.text(0, 1 - i * size / 560, part, fontsize=size, color=colour, family="monospace", va="top",
                transform=tx.transAxes)
    fig.savefig(path)
    plt.close(fig)
    return lines


def eval_config(cfg: VizConfig):
    """The EvalConfig to re-run with, and the episodes.jsonl to check against (None: nothing recorded)."""
    from alfredmat.alfred.splits import SPLIT_ALIASES
    from alfredmat.evaluate.config import EvalConfig
    from alfredmat.evaluate.records import RunDir
    from alfredmat.sim.episode import Limits
    from alfredmat.sim.recording import RecordingError

    if cfg.eval_dir:
        ed = Path(cfg.eval_dir)
        if not (ed / "config.toml").is_file():
            raise RecordingError(f"--eval {ed}: no config.toml (not an `alfredmat eval` output directory)")
        d = RunDir(ed).config()
        names = {f.name for f in fields(EvalConfig)} - {"limits", "out", "perception_profile", "language_profile"}
        kw: dict[str, Any] = {k: v for k, v in d.items() if k in names}
        if cfg.alfred_root:
            kw["alfred_root"] = cfg.alfred_root
        if cfg.split and SPLIT_ALIASES.get(cfg.split, cfg.split) != kw.get("split"):
            raise RecordingError(f"--split {cfg.split}: the evaluation {ed} is of {kw.get('split')}")
        return EvalConfig(out=cfg.out, limits=Limits(**d.get("limits", {})), **kw), ed / "episodes.jsonl"
    if not cfg.alfred_root:
        raise RecordingError("--alfred-root is required unless --eval DIR names an evaluation")
    if cfg.policy == "model":
        if not cfg.run and not cfg.checkpoint:
            raise RecordingError("--policy model needs --run RUN (or --checkpoint PATH, or --eval DIR)")
        if cfg.run and not Path(cfg.run).is_dir():
            raise RecordingError(f"--run {cfg.run}: no such run directory")
    ec = EvalConfig(cfg.alfred_root, cfg.split or "unseen", cfg.out, cfg.policy, run=cfg.run,
                    checkpoint=cfg.checkpoint, sample=cfg.sample, seed=cfg.seed, device=cfg.device,
                    expert_nav=cfg.expert_nav)
    default = Path(default_out(cfg.run, ec.split)) if cfg.run else None
    recorded = RunDir(default).identity() if default is not None else None
    if recorded is not None:
        import json

        ours = json.loads(json.dumps(ec.identity()))
        recorded.pop("shards", None), ours.pop("shards", None)  # the teacher-forced F1's input, not the episode's
        if recorded == ours:
            return ec, default / "episodes.jsonl"
    return ec, None


def run(cfg: VizConfig) -> dict[str, Any]:
    """Re-run the episode with recording, check it, write the video and the summary; returns what was done."""
    from alfredmat.alfred.splits import AlfredRoot
    from alfredmat.evaluate.inputs import resolve_inputs
    from alfredmat.evaluate.job import evaluate_episode
    from alfredmat.sim.recording import Recorder, RecordingError, check, find_episode, recorded_line

    t0 = time.perf_counter()
    ec, jsonl = eval_config(cfg)
    ar = AlfredRoot.find(ec.alfred_root)
    ep = find_episode(ar, ec.split, cfg.episode, cfg.index)
    recorder = Recorder()
    inventory = resolve_inputs(ec, ar, [ep], with_shards=False).inventory  # the one the evaluation used
    record = evaluate_episode(ar, ep, ec, None, inventory, recorder=recorder)
    recorded = recorded_line(jsonl, ep) if jsonl is not None else None
    if recorded is not None:
        check(record, recorded)
    rec = recorder.recording
    if rec is None:
        raise RecordingError("the episode ran without its recorder")
    t1 = time.perf_counter()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{rec.task_id}_{rec.repeat_idx}"
    frames = write_video(rec, out / f"{stem}.mp4", cfg.fps)
    lines = write_summary(rec, out / f"{stem}.png")
    t2 = time.perf_counter()
    return {"video": str(out / f"{stem}.mp4"), "summary": str(out / f"{stem}.png"), "frames": frames,
            "fps": cfg.fps, "lines": lines, "record": record, "checked": recorded is not None,
            "episode_s": round(t1 - t0, 2), "render_s": round(t2 - t1, 2)}
