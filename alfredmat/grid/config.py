"""A grid's settings: `GridConfig` (the cells and what each runs), `CellSpec` (one cell), `SubmititConfig`
(where the cells' jobs run with `--launcher submitit`) and `GridCommand` (`alfredmat grid`'s options:
a preset, a spec and axes that grid/cells.py's `grid_config` assembles into a GridConfig). Light (no
submitit, no torch), so that the command line generates its options from these fields."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Literal, get_args

from alfredmat.adversarial_config import STEPS, AdversarialConfig
from alfredmat.condition import Condition
from alfredmat.util.options import CONFIG_ONLY, flag

Launcher = Literal["local", "submitit"]
Cluster = Literal["slurm", "local"]
CLUSTERS: tuple[str, ...] = get_args(Cluster)


@dataclass(frozen=True)
class CellSpec:
    """One grid cell: a condition (perturbation set, α, optimiser, step, ε ratio) and a seed."""

    condition: Condition
    seed: int

    @property
    def name(self) -> str:
        """Directory name: readable and unique within a grid."""
        return f"{self.condition.name}-s{self.seed}"

    def __setstate__(self, state: dict) -> None:
        """A cell pickled by an alfredmat before the Condition (a queued submitit job's) loads as it was."""
        if "condition" not in state:
            state = dict(state)
            seed = state.pop("seed")
            state = {"condition": Condition(**state), "seed": seed}
        self.__dict__.update(state)


@dataclass
class GridConfig:
    """Options of `alfredmat grid`."""

    out: str
    shards: str  # a preprocess output (with train/) or the training split directory itself
    alfred_root: str
    cells: list[dict] = field(default_factory=list)  # perturb/alpha/optimizer combinations
    seeds: tuple[int, ...] = (0,)
    jobs: int = 1
    train_args: tuple[str, ...] = ()
    eval_args: tuple[str, ...] = ()
    dry_run: bool = False
    show_table: bool = True
    steps: tuple[str, ...] = ("literal",)  # crossed with every cell (`--step literal,scaled`)
    # perception profiles every cell is evaluated under (`--eval-perception oracle,low,medium,high`): no retraining
    eval_perception: tuple[str, ...] = ("oracle",)
    # ALFRED's subgoal evaluation of every cell (`--eval-subgoals all`), after the task evaluations
    eval_subgoals: str | None = None
    # language profiles every cell is evaluated under (`--eval-language original,paraphrase,...`), with the
    # oracle's perception; the original's evaluations are the perception profiles' own
    eval_language: tuple[str, ...] = ("original",)

    def __post_init__(self) -> None:
        from alfredmat.alfred.language_profiles import load_language_profile
        from alfredmat.alfred.perception import load_profile
        from alfredmat.sim.subgoal_eval import parse_subgoals

        if self.eval_subgoals is not None:
            parse_subgoals(self.eval_subgoals)  # a bad name fails here, before any cell runs
        if not self.eval_language:
            raise ValueError("eval_language: give at least one language profile")
        for p in self.eval_language:
            load_language_profile(p)  # a bad profile fails here, before any cell runs
        if not self.eval_perception:
            raise ValueError("eval_perception: give at least one perception profile")
        for p in self.eval_perception:
            load_profile(p)  # a bad profile fails here, before any cell runs
        if self.jobs < 1:
            raise ValueError(f"jobs: must be at least 1, got {self.jobs}")
        if not self.cells:
            raise ValueError("the grid has no cells: give --preset, --spec or --perturb/--alpha")
        bad = [s for s in self.steps if s not in STEPS]
        if bad or not self.steps:
            raise ValueError(f"step: expected some of {', '.join(STEPS)}, got {', '.join(self.steps) or 'none'}")

    def specs(self) -> list[CellSpec]:
        """Every cell, seeds innermost; duplicates removed (the baseline ignores α, optimiser and step)."""
        out: dict[str, CellSpec] = {}
        for c, step, seed in itertools.product(self.cells, self.steps, self.seeds):
            cond = Condition(c["perturb"], int(c["alpha"]), c["optimizer"], step, float(c.get("epsilon_ratio", 0.0)),
                             impl=c.get("impl", "auto"))
            spec = CellSpec(cond, seed)
            out.setdefault(spec.name, spec)
        return list(out.values())


@dataclass(frozen=True)
class SubmititConfig:
    """Where and how the cell jobs run (`alfredmat grid --launcher submitit`).

    Attributes:
        cluster: slurm | local (jobs as local processes).
        partition: SLURM partition.
        gpus_per_cell: GPUs per cell job.
        cpus_per_cell: CPU cores per cell job.
        mem_gb: memory per cell job in GB.
        timeout_min: time limit per job in minutes; a cell that hits it is requeued and resumes.
        array_parallelism: cell jobs running at once.
        slurm_options: further submitit `slurm_KEY` parameters or sbatch flags (KEY, VALUE).
        wait: stay until every job has ended (tests, --cluster local).
        poll_s: seconds between state checks with `wait` (default 1 s local, 60 s on SLURM).
    """

    cluster: Cluster = "slurm"
    partition: str | None = None
    gpus_per_cell: int = 1
    cpus_per_cell: int = 8
    mem_gb: float = 32.0
    timeout_min: int = 24 * 60
    array_parallelism: int = 64
    slurm_options: tuple[tuple[str, str], ...] = ()
    wait: bool = False
    poll_s: float | None = field(default=None, metadata=CONFIG_ONLY)

    def __post_init__(self) -> None:
        if self.cluster not in CLUSTERS:
            raise ValueError(f"cluster: expected one of {', '.join(CLUSTERS)}, got {self.cluster!r}")
        for name in ("gpus_per_cell", "cpus_per_cell", "mem_gb", "timeout_min", "array_parallelism"):
            low = 0 if name == "gpus_per_cell" else 1
            if getattr(self, name) < low:
                raise ValueError(f"{name.replace('_', '-')}: must be at least {low}, got {getattr(self, name)}")

    def parameters(self) -> dict:
        """`AutoExecutor.update_parameters` keywords: shared ones, then `slurm_*` ones."""
        params: dict = {"name": "alfredmat-grid", "timeout_min": self.timeout_min, "gpus_per_node": self.gpus_per_cell,
                        "cpus_per_task": self.cpus_per_cell, "mem_gb": float(self.mem_gb), "tasks_per_node": 1,
                        "nodes": 1, "slurm_array_parallelism": self.array_parallelism}
        if self.partition:
            params["slurm_partition"] = self.partition
        import submitit  # the extra alfredmat[cluster]: needed only to submit

        known = submitit.SlurmExecutor._valid_parameters()
        extra: dict[str, str] = {}
        for key, value in self.slurm_options:
            name = key.replace("-", "_")
            if name in known:
                params[f"slurm_{name}"] = int(value) if value.isdigit() else value
            else:  # not a submitit parameter: written as `#SBATCH --key=value`
                extra[key] = value
        if extra:
            params["slurm_additional_parameters"] = extra
        return params


def parse_slurm_options(items: list[str]) -> tuple[tuple[str, str], ...]:
    """['qos=high', 'constraint=a100'] → (('qos', 'high'), ('constraint', 'a100'))."""
    out = []
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"slurm-option: expected KEY=VALUE, got {item!r}")
        out.append((key.strip().removeprefix("--"), value.strip()))
    return tuple(out)


@dataclass(frozen=True)
class GridCommand:
    """`alfredmat grid`'s options, as given: the cells come from a preset, a spec and the axes (assembled by
    `grid.cells.grid_config`); the submitit options default to None so that a local grid refuses them.

    Attributes:
        out: grid directory; cells go to OUT/cells/<name>/.
        shards: shards directory of `alfredmat preprocess`.
        alfred_root: ALFRED root, for the evaluations.
        preset: paper-table3, paper-alpha or paper-epsilon (the ε-ratio calibration).
        spec: a grid spec TOML ([grid], [train] args, [eval] args).
        perturb: a perturbation set (l,g,s subset or none); repeat the option.
        alpha: alphas, crossed with the perturbation sets.
        adv_optimizer: optimisers: mat, villa, reference, rdrop.
        adv_impl: implementations, crossed with the optimisers: auto (each optimiser's default), fused,
            naive; rdrop runs naive only (its fused passes would be identical), so rdrop × fused is left out.
        seeds: seeds of every cell.
        step: MAT steps: literal (the paper's unit step, the default), scaled (η × unit direction); crossed
            with every cell.
        eval_perception: perception profiles every cell is evaluated under (oracle, low, medium, high,
            FILE.toml): RUN/eval-<profile>/; no retraining.
        eval_subgoals: also ALFRED's subgoal evaluation of every cell on both folds (all | TYPE,TYPE):
            RUN/eval/<split>/subgoals/, the report's closed-loop column.
        eval_language: language profiles every cell is evaluated under (original, paraphrase, typos, drop,
            synonyms, blind, FILE.toml): RUN/eval-lang-<profile>/; no retraining.
        jobs: cells run in parallel; the cores are shared out between them (--launcher local).
        train_args: extra `alfredmat train` options, quoted.
        eval_args: extra `alfredmat eval` options, quoted.
        dry_run: print every cell's commands and states; run nothing.
        launcher: local: cells run here, --jobs at a time | submitit: one scheduler job per cell (needs
            alfredmat[cluster]); returns once submitted.
        cluster: submitit: slurm | local (jobs as local processes).
        slurm_partition: submitit: SLURM partition.
        gpus_per_cell: submitit: GPUs per cell job.
        cpus_per_cell: submitit: CPU cores per cell job.
        mem_gb: submitit: memory per cell job in GB.
        timeout_min: submitit: time limit per job in minutes; a cell that hits it is requeued and resumes.
        slurm_array_parallelism: submitit: cell jobs running at once.
        slurm_option: submitit: KEY=VALUE, a further submitit `slurm_KEY` parameter or sbatch flag (e.g.
            qos=high, account=lab, constraint=a100); repeat the option.
        wait: submitit: stay until every job has ended (tests, --cluster local).
    """

    out: str
    shards: str
    alfred_root: str
    preset: str | None = None
    spec: str | None = None
    perturb: tuple[str, ...] = field(default=(), metadata=flag(multiple=True))
    alpha: tuple[str, ...] = (str(AdversarialConfig.alpha),)
    adv_optimizer: tuple[str, ...] = (AdversarialConfig.optimizer,)
    adv_impl: tuple[str, ...] = ("auto",)
    seeds: tuple[str, ...] = tuple(map(str, GridConfig.seeds))
    step: tuple[str, ...] = GridConfig.steps
    eval_perception: tuple[str, ...] = GridConfig.eval_perception
    eval_subgoals: str | None = GridConfig.eval_subgoals
    eval_language: tuple[str, ...] = GridConfig.eval_language
    jobs: int = GridConfig.jobs
    train_args: str = ""
    eval_args: str = ""
    dry_run: bool = GridConfig.dry_run
    launcher: Launcher = "local"
    cluster: Cluster | None = field(default=None, metadata=flag(shown=SubmititConfig.cluster))
    slurm_partition: str | None = None
    gpus_per_cell: int | None = field(default=None, metadata=flag(shown=str(SubmititConfig.gpus_per_cell)))
    cpus_per_cell: int | None = field(default=None, metadata=flag(shown=str(SubmititConfig.cpus_per_cell)))
    mem_gb: float | None = field(default=None, metadata=flag(shown=f"{SubmititConfig.mem_gb:g}"))
    timeout_min: int | None = field(default=None, metadata=flag(shown=str(SubmititConfig.timeout_min)))
    slurm_array_parallelism: int | None = field(default=None,
                                                metadata=flag(shown=str(SubmititConfig.array_parallelism)))
    slurm_option: tuple[str, ...] = field(default=(), metadata=flag(multiple=True))
    wait: bool = SubmititConfig.wait

    def check_launcher(self) -> None:
        """Each launcher's options only with that launcher (a ValueError naming the first one given)."""
        if self.launcher == "local":
            given = [k for k in SUBMITIT_OPTIONS if getattr(self, k) is not None]
            given += (["slurm_option"] if self.slurm_option else []) + (["wait"] if self.wait else [])
            if given:
                raise ValueError(f"--{given[0].replace('_', '-')} is an option of --launcher submitit")
        elif self.jobs != 1:
            raise ValueError("--jobs is an option of --launcher local (the scheduler runs the cell jobs)")

    def submitit(self) -> SubmititConfig:
        """The submitit launcher's settings: the options given, SubmititConfig's defaults for the others."""
        given = {SUBMITIT_OPTIONS[k]: getattr(self, k) for k in SUBMITIT_OPTIONS if getattr(self, k) is not None}
        return SubmititConfig(**given, slurm_options=parse_slurm_options(list(self.slurm_option)), wait=self.wait)


# GridCommand's submitit options that default to None → their SubmititConfig fields
SUBMITIT_OPTIONS = {"cluster": "cluster", "slurm_partition": "partition", "gpus_per_cell": "gpus_per_cell",
                    "cpus_per_cell": "cpus_per_cell", "mem_gb": "mem_gb", "timeout_min": "timeout_min",
                    "slurm_array_parallelism": "array_parallelism"}
