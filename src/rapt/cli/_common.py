"""Shared CLI helpers: the command group every CLI module registers on, error display, tables
and the options that declare a channel schema."""

from __future__ import annotations

import contextlib
import functools
import warnings

import typer
from rich.console import Console
from rich.markup import escape

from rapt.errors import RaptError
from rapt.evaluate.tables import calibration_lines, console, dump_json, fmt, metrics_table

err_console = Console(stderr=True, soft_wrap=True)


def friendly(fn):
    """Turn rapt's own errors into a one-line message and exit code 2, without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with readable_warnings():
                return fn(*args, **kwargs)
        except RaptError as exc:
            err_console.print(f"[bold red]error:[/] {exc}")
            raise typer.Exit(2) from None

    return wrapper


@contextlib.contextmanager
def readable_warnings():
    """Print each distinct Python warning once as one 'warning: ...' line, without the source
    line and file path that Python's default display adds."""
    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
        text = " ".join(str(message).split())
        if text in seen:
            return
        seen.add(text)
        kind = "" if category in (RuntimeWarning, UserWarning) else f" ({category.__name__})"
        err_console.print(f"[yellow]warning{kind}:[/] {escape(text)}", highlight=False)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


class Commands(typer.Typer):
    """A group of ``rapt`` commands. Each CLI module fills one (``@commands.command()``) and
    ``rapt.cli.main`` adds it to the top level (``app.add_typer``), so every command is
    registered the same way and every one reports rapt's errors through :func:`friendly`."""

    def __init__(self, **kwargs):
        kwargs.setdefault("add_completion", False)
        super().__init__(**kwargs)

    def command(self, *args, **kwargs):
        return _friendly_first(super().command(*args, **kwargs))

    def callback(self, *args, **kwargs):
        return _friendly_first(super().callback(*args, **kwargs))


def _friendly_first(register):
    """A decorator that registers :func:`friendly` of the function and returns the function."""

    def decorate(fn):
        register(friendly(fn))
        return fn

    return decorate


def schema_options() -> dict:
    """The options that declare what each channel is and its envelope (train and calibrate)."""
    return dict(
        schema_file=typer.Option(None, "--schema", help="Channel schema file (JSON/YAML with a "
                                 "'channels' list: name, role, joint, lo, hi, unit)."),
        roles=typer.Option(None, "--roles", help="Role map (JSON/YAML): {channel: role} or "
                           "{channel: {role: joint_vel, joint: left_knee, lo: .., hi: ..}}."),
        urdf=typer.Option(None, "--urdf", help="The robot's URDF or MJCF: joint position, "
                          "velocity and effort limits become the joint channels' envelopes."),
        joint_offsets=typer.Option(None, "--joint-offsets", help="With --urdf: JSON/YAML {joint: "
                                   "value} subtracted from joint positions in the data (a "
                                   "default pose)."),
        gyro_range=typer.Option(None, "--gyro-range", help="The IMU's full-scale range in rad/s "
                                "(34.9 for +-2000 deg/s): the gyro channels' envelope."),
        action_clip=typer.Option(None, "--action-clip", help="The policy's clip of its raw "
                                 "output: the last-action channels' envelope."),
    )  # fmt: skip


def declared_schema(dim_names, base, schema_file, roles, urdf, joint_offsets, gyro_range,
                    action_clip):  # fmt: skip
    """The schema the options declare (None: none given and none in the data), printed."""
    from rapt.envelopes import load_schema_options, undeclared

    given = (schema_file, roles, urdf, joint_offsets, gyro_range, action_clip)
    if all(v is None for v in given):
        return None
    schema = load_schema_options(list(dim_names), base, schema_file=schema_file,
                                 roles_file=roles, urdf=urdf, joint_offsets=joint_offsets,
                                 gyro_range=gyro_range, action_clip=action_clip)  # fmt: skip
    left = undeclared(schema)
    console.print(f"channels: {len(schema) - len(left)} of {len(schema)} declare an envelope"
                  + (f"; {len(left)} rely on the observed range (e.g. {', '.join(left[:3])})"
                     if left else ""))  # fmt: skip
    return schema


__all__ = ["Commands", "calibration_lines", "console", "declared_schema", "dump_json",
           "err_console", "fmt", "friendly", "metrics_table", "schema_options"]  # fmt: skip
