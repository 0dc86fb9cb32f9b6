"""An evaluation's settings, `EvalConfig`, checked when built, and where an evaluation of a run goes unless
told (`default_out`); torch-free, so the command line (which generates `alfredmat eval`'s options from
these fields) and the run directory's readers (evaluate/inputs.py) use it without the job."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

from alfredmat.sim.nav import EXPERT_NAV, ExpertNav
from alfredmat.util.options import CONFIG_ONLY, flag

if TYPE_CHECKING:  # the domain loads with the first config built, not with the command line's --help
    from alfredmat.alfred.language_profiles import LanguageProfile
    from alfredmat.alfred.perception import PerceptionProfile
    from alfredmat.sim.episode import Limits

Policy = Literal["model", "expert"]  # the command line lists a trained run first
Device = Literal["cpu", "cuda"]
POLICIES: tuple[str, ...] = get_args(Policy)
SUBGOALS_SUBDIR = "subgoals"  # ALFRED's subgoal mode, under an evaluation's directory
SCORABLE = ("train", "valid_seen", "valid_unseen")


def default_limits() -> Limits:
    """ALFRED's episode bounds (imported here: the world loads when a config is built)."""
    from alfredmat.sim.episode import Limits

    return Limits()


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run.

    Attributes:
        alfred_root: ALFRED checkout (data/json_2.1.0, data/splits/oct21.json, gen/layouts).
        split: seen | unseen | train (or valid_seen / valid_unseen); tests_* have no plans to score.
        out: output directory (episodes.jsonl, results.json, config.toml, states/); reruns resume.
            Default of the command line: `default_out`, RUN/eval/<split> (RUN/eval-<profile>/<split> for a
            noisy perception, RUN/eval-lang-<profile>/<split> for another language, .../subgoals).
        policy: model: a trained run | expert: replay of the demonstration.
        run: training run directory (policy model).
        checkpoint: checkpoint file or step directory (default: the run's last).
        sample: sample type and argument as the reference code does (seeded), instead of argmax.
        seed: sampling seed.
        shards: the split's shards for the teacher-forced F1 (default: next to the run's training shards).
        device: where the model runs.
        limit: only the first N episodes of the split (after --every).
        every: every K-th episode of the split: a subset spread over scenes and task types (the split
            lists the trials grouped, so its first N are not representative).
        max_subgoals: stop each episode after K subgoals (partial final states).
        dump_states: write final states to OUT/states/<task_id>_<repeat_idx>.json (docs/contracts.md).
        dump_observations: write the agent's map at every subgoal to
            OUT/observations/<task_id>_<repeat_idx>.jsonl, in the shard columns' encoding (docs/contracts.md).
        expert_nav: expert: A* to the expert's poses | computed: the world's own poses on the floor plan's
            lattice (no borrowed cells: what a model gets) | replay: the expert's own steps.
        inventory: static-object inventory file (default: SHARDS/inventory.json of the run's shards, else
            the root's, built once and cached).
        limits: ALFRED's episode bounds.
        perception: perception profile of the agent's map: oracle (perfect) | low | medium | high |
            FILE.toml (docs/evaluation.md); the world judges the true state.
        perception_seed: seed of the perception noise (per episode with its trial and repeat index).
        perception_profile: the resolved profile with its parameters (set from `perception`).
        language: language profile of the goal instruction the agent reads: original | paraphrase | typos |
            drop | synonyms | blind | FILE.toml (docs/evaluation.md).
        language_seed: seed of the language changes (per episode with its trial and repeat index).
        language_profile: the resolved language profile (set from `language`).
    """

    alfred_root: str
    split: str = field(metadata=flag(default="unseen"))  # the command line scores the unseen fold unless told
    out: str = field(metadata=flag(default=None))  # the command line's default: `default_out`
    # the library's callers replay the demonstrations; the command line scores a trained run
    policy: Policy = field(default="expert", metadata=flag(default="model"))
    limit: int | None = field(default=None, metadata=flag(min=0))
    max_subgoals: int | None = field(default=None, metadata=flag(min=0))
    dump_states: bool = False
    dump_observations: bool = False
    expert_nav: ExpertNav = "expert"
    inventory: str | None = None
    limits: Limits = field(default_factory=default_limits, metadata=CONFIG_ONLY)
    run: str | None = None
    checkpoint: str | None = None
    sample: bool = False
    seed: int = 0
    shards: str | None = None
    device: Device = "cpu"
    every: int = field(default=1, metadata=flag(min=1))
    perception: str = "oracle"
    perception_seed: int = 0
    perception_profile: PerceptionProfile | None = field(default=None, metadata=CONFIG_ONLY)
    language: str = "original"
    language_seed: int = 0
    language_profile: LanguageProfile | None = field(default=None, metadata=CONFIG_ONLY)

    def __post_init__(self) -> None:
        from alfredmat.alfred.language_profiles import load_language_profile
        from alfredmat.alfred.perception import load_profile
        from alfredmat.alfred.splits import SPLIT_ALIASES
        from alfredmat.sim.episode import Limits

        object.__setattr__(self, "perception_profile", load_profile(self.perception))
        object.__setattr__(self, "language_profile", load_language_profile(self.language))
        split = SPLIT_ALIASES.get(self.split, self.split)
        if split.startswith("tests"):
            raise ValueError(f"EvalConfig.split={self.split!r}: test splits have no plans, nothing can be scored")
        if split not in SCORABLE:
            raise ValueError(f"EvalConfig.split={self.split!r}: expected seen, unseen or train")
        object.__setattr__(self, "split", split)
        if self.policy not in POLICIES:
            raise ValueError(f"EvalConfig.policy={self.policy!r}: not implemented (available: {', '.join(POLICIES)})")
        if self.policy == "model" and not (self.run or self.checkpoint):
            raise ValueError("EvalConfig.run: --policy model needs --run RUN (or --checkpoint PATH)")
        if self.expert_nav not in EXPERT_NAV:
            raise ValueError(f"EvalConfig.expert_nav={self.expert_nav!r}: expected one of {EXPERT_NAV}")
        if self.limit is not None and self.limit < 0:
            raise ValueError(f"EvalConfig.limit={self.limit}: must be >= 0")
        if self.every < 1:
            raise ValueError(f"EvalConfig.every={self.every}: must be >= 1")
        if self.max_subgoals is not None:
            object.__setattr__(self, "limits", Limits(**{**asdict(self.limits), "max_subgoals": self.max_subgoals}))

    def identity(self) -> dict[str, Any]:
        """The fields a resumed run must share with the recorded one."""
        d = asdict(self)
        for k in ("out", "limit", "every"):
            d.pop(k)
        if self.noisy is None:  # as before perception profiles existed: earlier evaluations resume
            for k in ("perception", "perception_seed", "perception_profile"):
                d.pop(k)
        if self.reworded is None:  # as before language profiles existed
            for k in ("language", "language_seed", "language_profile"):
                d.pop(k)
        return d

    @property
    def reworded(self) -> LanguageProfile | None:
        """The language profile when it is not the original."""
        p = self.language_profile
        return None if p is None or p.is_original else p

    @property
    def noisy(self) -> PerceptionProfile | None:
        """The perception profile when it is not the oracle."""
        p = self.perception_profile
        return None if p is None or p.is_oracle else p


def default_out(run: str | Path | None, split: str, policy: str = "model", perception: str = "oracle",
                language: str = "original", subgoals: bool = False) -> str:
    """Where an evaluation of RUN goes unless told: RUN/eval/<split> for the oracle and the original wording,
    RUN/eval-<profile>/<split> for a noisy perception, RUN/eval-lang-<profile>/<split> (or
    RUN/eval-<profile>-lang-<profile>/) for another language, and .../subgoals for ALFRED's subgoal mode.
    Only a model's evaluation has a run to write into (a ValueError otherwise)."""
    from alfredmat.alfred.language_profiles import language_dir_name, load_language_profile
    from alfredmat.alfred.perception import eval_dir_name, load_profile
    from alfredmat.alfred.splits import SPLIT_ALIASES

    base = language_dir_name(eval_dir_name(load_profile(perception)), load_language_profile(language))
    if policy != "model" or run is None:
        raise ValueError("--out is required unless --policy model --run RUN is given")
    return str(Path(run) / base / SPLIT_ALIASES.get(split, split) / (SUBGOALS_SUBDIR if subgoals else ""))


def check_subgoal_mode(cfg: EvalConfig) -> None:
    """ALFRED's subgoal mode scores subgoals, not whole tasks: what only a whole task has is refused."""
    if cfg.dump_states or cfg.dump_observations:
        raise ValueError("--subgoals: --dump-states and --dump-observations are for whole tasks only")
    if cfg.reworded is not None:
        raise ValueError("--subgoals: --language is for whole tasks only (the subgoal mode reads each episode's own goal)")
