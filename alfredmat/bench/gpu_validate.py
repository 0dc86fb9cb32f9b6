"""`alfredmat bench gpu --dry-run`: every action of the plan checked without CUDA: each command line parsed by
the CLI's own parser (a renamed option fails), torchrun's options by its argparse, each library call bound to
its signature, the inputs and the work directory checked."""

from __future__ import annotations

import inspect
import os
from pathlib import Path
from typing import Any

from alfredmat.bench.gpu_calls import CALLS, LMS
from alfredmat.bench.gpu_plan import Step


def parse_cli(app: Any, args: list[str]) -> None:
    """Parse `alfredmat ARGS` with the CLI's own typer `app` (or its click command), without running it
    (ValueError if it refuses).

    Unknown options, bad choices (the options' callbacks run) and missing required options all fail here. The
    command line hands its app in (`run(cfg, app)`), so this module does not import the CLI that imports it.
    """
    import typer.main

    # typer 0.29 vendors its own click, so the classes are recognised by their methods, not by `import click`.
    cmd: Any = app if hasattr(app, "make_context") else typer.main.get_command(app)  # a click command, or typer's app
    ctx = cmd.context_class(cmd, info_name="alfredmat")
    args = list(args)
    try:
        while hasattr(cmd, "list_commands"):  # a group: descend to the named command
            if not args:
                raise ValueError("no command given")
            sub = cmd.get_command(ctx, args[0])
            if sub is None:
                raise ValueError(f"no such command {args[0]!r}")
            name, args = args[0], args[1:]
            if hasattr(sub, "list_commands"):
                ctx = sub.context_class(sub, info_name=name, parent=ctx)
            else:
                with sub.make_context(name, args, parent=ctx):
                    pass
            cmd = sub
    except Exception as e:  # click's UsageError family (NoSuchOption, BadParameter, MissingParameter)
        if not hasattr(e, "format_message"):
            raise
        raise ValueError(e.format_message()) from None


def validate_argv(app: Any, argv: list[str]) -> None:
    """Validate one planned command line: alfredmat's part by parse_cli, torchrun's by its argparse, scripts exist."""
    if argv[1:3] == ["-m", "alfredmat"]:
        parse_cli(app, argv[3:])
    elif argv[1:3] == ["-m", "torch.distributed.run"]:
        from torch.distributed.run import get_args_parser

        i = argv.index("-m", 3)
        try:
            get_args_parser().parse_args(argv[3:i] + ["dummy.py"])
        except SystemExit:
            raise ValueError(f"torchrun refuses its options {argv[3:i]}") from None
        if argv[i + 1] != "alfredmat":
            raise ValueError(f"torchrun should run -m alfredmat, not {argv[i + 1]!r}")
        parse_cli(app, argv[i + 2:])
    elif not Path(argv[1]).is_file():
        raise ValueError(f"script {argv[1]} does not exist")


def validate(steps: list[Step], work: Path, alfred_src: Path, app: Any) -> list[str]:
    """Every action of the plan checked without CUDA (command lines by the CLI's `app`); returns the errors (each also set on its action)."""
    errors = []
    if work.exists() and any(work.iterdir()):
        errors.append(f"work directory {work} is not empty (train refuses non-empty run directories)")
    elif not os.access(next(p for p in [work, *work.parents] if p.exists()), os.W_OK):
        errors.append(f"work directory {work} cannot be created")
    if not (alfred_src / "unpack.py").is_file():
        errors.append(f"the ALFRED data is missing: {alfred_src}/unpack.py")
    for step in steps:
        for a in step.actions:
            try:
                if a.argv:
                    validate_argv(app, a.argv)
                else:
                    fn = CALLS.get(a.call or "")
                    if fn is None:
                        raise ValueError(f"no such call {a.call!r}")
                    try:
                        inspect.signature(fn).bind(**a.kwargs)
                    except TypeError as e:
                        raise ValueError(f"{a.call}: {e}") from None
                    if a.call == "make_bert_base_lm":
                        from alfredmat.model.language import minilm_path

                        minilm_path()  # its tokenizer (bert-base-uncased's vocabulary) is needed
                    if a.kwargs.get("lm", "bert-base") not in LMS:
                        raise ValueError(f"{a.call}: lm must be one of {', '.join(LMS)}")
            except ValueError as e:
                a.error = str(e)
                errors.append(f"{step.name}: {e}")
    return errors
