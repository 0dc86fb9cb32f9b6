"""Typer options generated from the jobs' config dataclasses: one option per field, so that no default,
choice or help text is written twice.

Each field gives its option: the name (the field's, or its `Flag.name`), the type (a `Literal` is the
option's choices, a `tuple[str, ...]` comma-separated text), the default (the field's, or the command
line's own where `Flag.default` says so) and the help (the field's comment in the class's `Attributes:`
section, parsed once). A section (a field whose type is a dataclass, as in TrainConfig) contributes its
fields' options. Fields marked `CONFIG_ONLY` (alfredmat/util/options.py) have none.

Why a generator of our own rather than tyro or draccus: typer stays the command line (its one-line errors,
its help layout, and options such as --json that are no setting), the configs stay plain frozen dataclasses
that the run directories' readers share, and --help must import no torch, so the generator reads only the
torch-free config modules. The mechanism is typer's own: typer reads a command's parameters with
`inspect.signature`, which honours `__signature__`, so `config_options` gives the command function a
synthesized signature with one keyword parameter per field, and calls it with the values keyed by the
fields' dotted names (`**settings`).
"""

from __future__ import annotations

import functools
import inspect
import re
import sys
from collections.abc import Callable
from dataclasses import MISSING, Field, dataclass, fields, is_dataclass, replace
from pathlib import Path
from types import UnionType
from typing import Any, Union, get_args, get_origin

import typer

from alfredmat.util.options import FIELD_DEFAULT, Flag, field_docs, flag_of


@dataclass(frozen=True)
class Option:
    """One generated option: the field it sets (dotted path), its parameter name, annotation and typer info."""

    path: str
    name: str
    annotation: Any
    info: Any  # typer.models.OptionInfo


def split_list(value: str) -> tuple[str, ...]:
    """'a,b,c' → ('a', 'b', 'c')."""
    return tuple(v.strip() for v in value.split(",") if v.strip())


def shown_default(value: object, decls: str = "") -> str:
    """A default as --help writes it: 5e-5 not 5e-05, l,g,s for a tuple, the flag's name for a boolean."""
    if isinstance(value, bool):
        on, _, off = decls.partition("/")
        return (on if value else off).strip()
    if isinstance(value, tuple):
        return ",".join(map(str, value)) or "none"
    if isinstance(value, float):
        return re.sub(r"e([+-])0*(\d)", r"e\1\2", f"{value:g}").replace("e+", "e")
    return str(value)


def help_text(doc: str) -> str:
    """A field's comment as option help: capitalised (unless it opens with a choice, `literal: ...`, or a
    symbol, `λ of ...`), with rich's markup brackets escaped ([grid] stays)."""
    if re.match(r"[a-z]", doc) and not re.match(r"[\w-]+(:| \|)", doc):
        doc = doc[:1].upper() + doc[1:]
    return re.sub(r"(?<!\\)\[", r"\\[", doc)


def _field_default(f: Field) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return ...


def _without_none(t: Any) -> Any:
    """`X | None` → X."""
    if get_origin(t) in (Union, UnionType):
        args = [a for a in get_args(t) if a is not type(None)]
        return args[0] if len(args) == 1 else t
    return t


def _converter(parse: Callable[[str], Any]) -> Callable[[Any], Any]:
    """A typer callback that turns the option's text into the field's value (a ValueError: a usage error)."""
    def convert(value: Any) -> Any:
        if value is None:
            return None
        try:
            return parse(value)
        except ValueError as e:
            raise typer.BadParameter(str(e)) from None
    return convert


def _option(f: Field, t: Any, doc: str, unset_is_none: bool) -> Option:
    fl: Flag = flag_of(f)
    base = _without_none(t)
    default = _field_default(f)
    parse = fl.parse
    if fl.multiple:
        annotation: Any = list[str]
    elif get_origin(base) is tuple:
        annotation, parse = str, parse or split_list
    else:
        annotation = str if base is Path else base
    own = fl.default if fl.default is not FIELD_DEFAULT else default
    kwargs: dict[str, Any] = {"help": help_text(doc), "min": fl.min}
    decls = fl.decls
    if unset_is_none and own is not ...:  # applied later (e.g. over a --config file): --help shows the real one
        shown = fl.shown or shown_default(default, decls[0] if decls else f"--{f.name}/--no-{f.name}")
        kwargs["show_default"] = shown if shown not in ("", "None") else False
        own = None
    elif fl.shown is not None:
        kwargs["show_default"] = fl.shown
    if isinstance(own, tuple):
        own = list(own) if fl.multiple else ",".join(map(str, own))
    if parse is not None:
        kwargs["callback"] = _converter(parse)
    if own is None and not fl.multiple:
        annotation = annotation | None
    return Option(f.name, fl.name or f.name, annotation, typer.Option(own, *decls, **kwargs))


def field_type(cls: type, f: Field) -> Any:
    """A field's type, its annotation evaluated in the class's module (only for the fields with options: a
    config-only field may name a type its module imports for type checkers alone, to stay light)."""
    return eval(f.type, vars(sys.modules[cls.__module__])) if isinstance(f.type, str) else f.type


def options(cls: type, unset_is_none: bool = False) -> list[Option]:
    """The options of a config dataclass and its sections, in field order. `unset_is_none`: every option
    defaults to None (an option not given sets nothing), its help showing the field's default."""
    docs = field_docs(cls)
    out: list[Option] = []
    for f in fields(cls):
        fl = flag_of(f)
        if fl.config_only or not f.init:
            continue
        t = field_type(cls, f)
        if is_dataclass(t):
            sub = options(t, unset_is_none)
            out += [replace(o, path=f"{f.name}.{o.path}") for o in sub if fl.only is None or o.path in fl.only]
        else:
            out.append(_option(f, t, docs.get(f.name, ""), unset_is_none))
    return out


def config_options(*groups: list[Option]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Give a command `def cmd(<its own options>, **settings)` one option per field of `groups`; the
    command receives the fields' values in `settings`, keyed by their dotted names."""
    generated = [o for g in groups for o in g]

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in inspect.signature(fn).parameters.values()
               if p.kind is not inspect.Parameter.VAR_KEYWORD]
        params = own + [inspect.Parameter(o.name, inspect.Parameter.KEYWORD_ONLY, default=o.info,
                                          annotation=o.annotation) for o in generated]
        names = [p.name for p in params]
        if len(names) != len(set(names)):
            raise TypeError(f"{fn.__name__}: two options of one name in {names}")

        @functools.wraps(fn)
        def command(**given: Any) -> Any:
            settings = {o.path: given.pop(o.name) for o in generated}
            return fn(**given, **settings)

        command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        return command

    return decorate
