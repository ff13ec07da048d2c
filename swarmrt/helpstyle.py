"""``--help`` and bad-value errors in the usual command-line style, whatever typer version
renders them.

Recent typer (≥ 0.2x, with its own copy of click) labels options with Python type names —
``--report <bool>``, ``--set <list[str]>``, ``--duration <float>`` — and required arguments as
``{topology}`` in the usage line. :func:`conventional_help` makes every command of an app show
``TOPOLOGY`` in the usage line, ``FLOAT`` / ``INTEGER`` / ``TEXT`` / ``PATH`` (or the choices)
after an option that takes a value, and nothing after a flag. ``tests/test_help.py`` renders every
command's help and fails on a Python type name, so a typer upgrade that changes these hooks shows.

The same typer converts option values with pydantic and prints its wording ("Input should be a
valid number, unable to parse string as a number"); :class:`ConventionalCommand` says
``'abc' is not a number`` instead.
"""

from __future__ import annotations

import types
from pathlib import Path
from typing import Any, get_args, get_origin

import typer
import typer.core

_WORDS: dict[Any, str] = {float: "FLOAT", int: "INTEGER", str: "TEXT", Path: "PATH",
                          bool: "BOOLEAN"}


def _word(annotation: Any) -> str:
    if get_origin(annotation) is list:
        (item,) = get_args(annotation)
        return _word(item)
    if isinstance(annotation, type) and issubclass(annotation, Path):
        return "PATH"
    return _WORDS.get(annotation, "VALUE")


def _type_label(param: Any) -> str | None:
    """What follows an option in the help: None for a flag, else the value's kind."""
    if getattr(param, "is_flag", False):
        return None
    desc = getattr(param, "type_descriptor", None)
    if desc is None:
        return None
    if desc.is_choice and desc.choices:
        return "|".join(str(c) for c in desc.choices)
    return _word(desc.annotation)


def _restyle(param: Any) -> None:
    label = _type_label(param)
    param.display_type = types.MethodType(lambda self, ctx: label or "", param)
    param.display_type_rich = types.MethodType(lambda self, ctx: label, param)
    if isinstance(param, typer.core.TyperArgument):
        if param.metavar is None:
            param.metavar = param.name.upper()
        usage = param.metavar if param.required else f"[{param.metavar}]"
        usage += "..." if param.nargs != 1 else ""
        param._usage_display_name = types.MethodType(lambda self: usage, param)


#: pydantic's error types → what the value is not
_NOT = {"float_parsing": "a number", "float_type": "a number", "int_parsing": "a whole number",
        "int_from_float": "a whole number", "int_type": "a whole number",
        "bool_parsing": "true or false", "finite_number": "a finite number"}


def plain_value_error(exc: typer.BadParameter) -> typer.BadParameter:
    """``exc`` with pydantic's wording replaced (when its cause is a pydantic error we know)."""
    cause = exc.__cause__
    errors = getattr(cause, "errors", None)
    if callable(errors):
        try:
            err = errors()[0]
        except (IndexError, TypeError):
            return exc
        word = _NOT.get(err.get("type", ""))
        if word is not None:
            exc.message = f"{err.get('input')!r} is not {word}"
    return exc


class ConventionalCommand(typer.core.TyperCommand):
    """A typer command whose parameters render in the usual style (see the module doc)."""

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)
        for p in params:
            _restyle(p)
        return params

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)
        except typer.BadParameter as exc:
            raise plain_value_error(exc) from exc.__cause__


class ConventionalGroup(typer.core.TyperGroup):
    """The app's group (``swarmrt --help``), in the same style."""

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)
        for p in params:
            _restyle(p)
        return params


def conventional_help(app: typer.Typer) -> typer.Typer:
    """Give every command registered on ``app`` (and the app itself) the usual help style; call
    it after the last ``@app.command``."""
    app.info.cls = ConventionalGroup
    for info in app.registered_commands:
        if info.cls in (None, typer.core.TyperCommand):  # typer fills in its default class
            info.cls = ConventionalCommand
    return app
