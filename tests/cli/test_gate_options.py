"""'rapt calibrate' takes its gate options from GateConfig: a new field is a new option."""

from __future__ import annotations

import re
from dataclasses import dataclass, fields

import typer
from typer.testing import CliRunner

from rapt.calibrate import GateConfig
from rapt.cli._gates import with_gate_options
from rapt.cli.calibrate import calibrate_command


@dataclass(frozen=True)
class WiderGateConfig(GateConfig):
    """GateConfig with one more setting, as a later release might add."""

    spike_margin: float = 0.25
    """Extra margin on single-step spikes, in units of the boundary."""


def _app(command) -> typer.Typer:
    app = typer.Typer()
    app.command("calibrate")(command)
    app.command("noop", hidden=True)(lambda: None)  # keep 'calibrate' a named subcommand
    return app


def _help(command) -> str:
    out = CliRunner().invoke(_app(command), ["calibrate", "--help"]).output
    return " ".join(re.sub("[│╭╮╰╯─]", " ", out).split())  # the text, without the help's boxes


def test_a_new_gate_config_field_appears_as_a_calibrate_option():
    """The field added to a GateConfig copy is an option, explained by its docstring."""
    text = _help(calibrate_command(WiderGateConfig))
    assert "--spike-margin" in text
    assert "Extra margin on single-step spikes, in units of the boundary. (default 0.25)" in text
    assert "--spike-margin" not in _help(calibrate_command())


def test_every_gate_setting_is_an_option_of_calibrate():
    """Each GateConfig field is on the command line (persistence as one K/N option)."""
    text = _help(calibrate_command())
    for f in fields(GateConfig):
        if f.name.startswith("persistence_"):
            continue
        flag = f.name.replace("_", "-")
        assert (f"--{flag.removeprefix('use-')}" in text), f.name
    assert "--persistence K/N" in text and "--no-range" in text and "--warmup" in text
    assert "One of: per_hour, envelope, target_far." in text and "One of: auto, on, off." in text


def test_given_options_reach_the_command_as_gate_settings():
    """Only the options given are passed on, by field name; K/N is split into its two fields."""
    seen = {}

    def run(name: str = typer.Argument(...), *, gates: dict) -> None:
        seen.update(gates, name=name)

    app = _app(with_gate_options(run, WiderGateConfig))
    r = CliRunner().invoke(app, ["calibrate", "x", "--spike-margin", "0.5", "--persistence",
                                 "3/5", "--no-cusum", "--mode", "envelope"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert seen == {"name": "x", "spike_margin": 0.5, "persistence_k": 3, "persistence_n": 5,
                    "use_cusum": False, "mode": "envelope"}  # fmt: skip
    cfg = WiderGateConfig(**{k: v for k, v in seen.items() if k != "name"})
    assert cfg.spike_margin == 0.5  # and the checkpoint keeps it: asdict / from_dict by field


def test_a_malformed_persistence_names_the_value_and_the_fix():
    """'--persistence 3' is refused with the K/N form to write instead."""
    from rapt.errors import ConfigError

    def run(*, gates: dict) -> None:  # pragma: no cover - never reached
        pass

    r = CliRunner().invoke(_app(with_gate_options(run)), ["calibrate", "--persistence", "3"])
    assert isinstance(r.exception, ConfigError) and "'3'" in str(r.exception)
    assert "K/N, e.g. 3/5" in str(r.exception)


def test_a_new_gate_setting_shows_in_the_summary_when_it_is_not_its_default():
    """The one-line gate summary of 'rapt calibrate' and 'rapt info' names a changed new field."""
    from rapt.calibrate.summary import describe_gates

    assert "spike_margin" not in describe_gates(WiderGateConfig())
    assert "spike_margin 0.5" in describe_gates(WiderGateConfig(spike_margin=0.5))
    assert describe_gates(GateConfig(persistence_k=3, persistence_n=5)).count("persistence 3/5") == 1
