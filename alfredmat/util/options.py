"""How a config field appears on the command line, said where the field is defined.

A job's config dataclass is the one source of its settings: each field's type, default and comment (the
Google-style `Attributes:` section of the class docstring) are what `alfredmat/cli_options.py` turns into
one command-line option. What the dataclass cannot say by itself goes into the field's metadata as a
`Flag` (`field(default=..., metadata=flag(min=1))`): another option name, a minimum, the command line's
own default where it must differ, or that the field has no option at all (`CONFIG_ONLY`). Torch-free and
typer-free, so that the config modules (and the domain layer) stay importable anywhere.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

KEY = "cli"  # the dataclass field metadata key of a Flag
FIELD_DEFAULT: Any = object()  # Flag.default: the option's default is the field's own


@dataclass(frozen=True)
class Flag:
    """A field's option, where it differs from what the field says.

    Attributes:
        name: the option's parameter name (--adv-optimizer for `optimizer`: name="adv_optimizer").
        decls: explicit declarations, e.g. ("--lm-frozen/--lm-trainable",) or ("--eval",).
        default: the command line's own default (... = required); FIELD_DEFAULT: the field's.
        min: the smallest value the option accepts.
        parse: turns the option's text into the field's value; a ValueError is a usage error.
        multiple: the option may be repeated (a tuple field collects every value).
        only: for a section (a dataclass field): the only sub-fields with options; the rest are config-only.
        config_only: no option; set in a config file or by the job itself.
        shown: the default --help shows where the option's own is None (a setting applied later).
    """

    name: str | None = None
    decls: tuple[str, ...] = ()
    default: Any = FIELD_DEFAULT
    min: int | None = None
    parse: Callable[[str], Any] | None = None
    multiple: bool = False
    only: tuple[str, ...] | None = None
    config_only: bool = False
    shown: str | None = None


def flag(**kwargs: Any) -> dict[str, Flag]:
    """Field metadata: `field(default=1, metadata=flag(min=1))`."""
    return {KEY: Flag(**kwargs)}


CONFIG_ONLY = flag(config_only=True)


def flag_of(f: dataclasses.Field) -> Flag:
    """The field's Flag (an empty one when it has none)."""
    return f.metadata.get(KEY) or Flag()


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Field → its comment, from the class docstring's `Attributes:` section (`name: text`, continued on
    deeper-indented lines; `a, b: text` and `a / b: text` document several fields at once)."""
    lines = (cls.__doc__ or "").expandtabs().splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return {}
    docs: dict[str, str] = {}
    names: list[str] = []
    indent = None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        depth = len(line) - len(line.lstrip())
        indent = depth if indent is None else indent
        if depth < indent:
            break
        m = re.match(r"\s*([\w ,/]+?):\s+(.*)", line) if depth == indent else None
        if m:
            names = [n.strip() for n in re.split(r"[,/]", m.group(1)) if n.strip()]
            for n in names:
                docs[n] = m.group(2).strip()
        else:
            for n in names:
                docs[n] += " " + line.strip()
    return docs
