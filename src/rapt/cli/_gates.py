"""The gate options of ``rapt calibrate``, generated from :class:`rapt.calibrate.GateConfig`.

Every field becomes an option, named after the field, typed from its annotation and explained by
its docstring, so a new gate setting is on the command line with no edit here. Each option
defaults to "not given": a recalibration keeps the checkpoint's current value
(:func:`rapt.monitor.calibrate.recalibration_config`), else the field's default.

A few spellings are older than this adapter and kept: ``use_X`` is ``--X/--no-X``,
``warmup_steps`` also answers to ``--warmup``, and ``persistence_k`` / ``persistence_n`` are one
``--persistence K/N`` (:func:`rapt.calibrate.gates.parse_persistence`).
"""

from __future__ import annotations

import ast
import functools
import inspect
import textwrap
import typing
from collections.abc import Callable
from dataclasses import MISSING, fields
from typing import Any, Literal

import typer

from rapt.calibrate.gates import GateConfig, parse_persistence

PAIRS = {"persistence": (("persistence_k", "persistence_n"), parse_persistence, "K/N")}
"""Options that set two fields from one value: name -> (fields, parser, metavar)."""
ALIASES = {"warmup_steps": ("--warmup",)}
"""Further spellings an option answers to."""


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each dataclass field of ``cls`` (and its bases), read from source."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object:
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)):  # fmt: skip
                docs[node.target.id] = " ".join(after.value.value.split()).replace("``", "'")
    return docs


PANEL = "Gate settings (not given: the checkpoint's current value)"


def _help(doc: str, default: Any) -> str:
    shown = "on" if default is True else "off" if default is False else f"{default}"
    return f"{doc} (default {shown})"


def gate_parameters(cls: type = GateConfig) -> list[inspect.Parameter]:
    """One keyword-only typer parameter per option of ``cls`` (see the module docstring)."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    paired = {f: name for name, (fs, _, _) in PAIRS.items() for f in fs}
    params, done = [], set()
    for f in fields(cls):
        default = f.default if f.default is not MISSING else None
        if f.name in paired:
            name = paired[f.name]
            if name in done:
                continue
            done.add(name)
            fs, _, metavar = PAIRS[name]
            defaults = "/".join(str(getattr(cls(), x)) for x in fs)
            doc = " ".join(docs.get(x, "") for x in fs).strip()
            opt = typer.Option(None, f"--{name}", metavar=metavar, help=_help(doc, defaults),
                               rich_help_panel=PANEL)  # fmt: skip
            params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=opt,
                                            annotation=str | None))  # fmt: skip
            continue
        tp = hints[f.name]
        flag = f.name.replace("_", "-")
        if tp is bool:
            on = flag.removeprefix("use-")
            decls = [f"--{on}/--no-{on}"]
        else:
            decls = [f"--{flag}", *ALIASES.get(f.name, ())]
        kw: dict[str, Any] = {"rich_help_panel": PANEL}
        doc = docs.get(f.name, "")
        if typing.get_origin(tp) is Literal:
            choices = typing.get_args(tp)
            kw["metavar"] = "[" + "|".join(choices) + "]"
            doc += f" One of: {', '.join(choices)}."
            tp = str  # checked by GateConfig, whose error names the value and the choices
        params.append(inspect.Parameter(
            f.name, inspect.Parameter.KEYWORD_ONLY, annotation=tp | None,
            default=typer.Option(None, *decls, help=_help(doc, default), **kw)))  # fmt: skip
    return params


def with_gate_options(fn: Callable[..., Any], cls: type = GateConfig) -> Callable[..., Any]:
    """``fn`` (which takes ``gates``: the settings given, by field name) with the gate options of
    ``cls`` in its command-line signature."""
    sig = inspect.signature(fn, eval_str=True)
    own = [p for n, p in sig.parameters.items() if n != "gates"]
    extra = gate_parameters(cls)
    clash = {p.name for p in own} & {p.name for p in extra}
    if clash:
        raise TypeError(f"{fn.__name__}: parameters {sorted(clash)} clash with gate settings")

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        gates: dict[str, Any] = {}
        for p in extra:
            value = kwargs.pop(p.name, None)
            if value is None:
                continue
            if p.name in PAIRS:
                fs, parse, _ = PAIRS[p.name]
                gates.update(zip(fs, parse(value)))
            else:
                gates[p.name] = value
        return fn(*args, gates=gates, **kwargs)

    wrapper.__signature__ = sig.replace(parameters=own + extra)  # type: ignore[attr-defined]
    wrapper.__annotations__ = {p.name: p.annotation for p in own + extra}
    del wrapper.__wrapped__  # typer reads the signature above, not fn's
    return wrapper


__all__ = ["field_docs", "gate_parameters", "with_gate_options"]
