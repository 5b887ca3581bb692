"""Faults: identical before onset, different after, observation faults reach the policy input."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.errors import ConfigError
from rapt.sim.faults import FAULT_TYPES, FAULTS, make_fault, parse_faults

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim.assets import assets_available, install_hint  # noqa: E402

needs_assets = pytest.mark.skipif(
    not assets_available(), reason=f"holosoma assets missing; install with: {install_hint()}"
)

ONSET = 60
SECONDS = 2.4


def test_there_are_fifteen_documented_categories():
    """The paper's 15 categories, each with a range string and a kind."""
    assert len(FAULTS) == 15
    for cls in FAULT_TYPES.values():
        assert cls.ranges and cls.kind in {"physics", "actuator", "action", "observation", "init"}


def test_unknown_fault_lists_known_names():
    """A typo names the value and the valid choices."""
    with pytest.raises(ConfigError, match=r"unknown fault 'pussh'; known: push, payload, friction"):
        parse_faults("pussh")
    assert parse_faults("all") == list(FAULTS) and parse_faults("none") == []


@pytest.mark.parametrize("name", FAULTS)
def test_sampled_parameters_are_json_and_in_range(name):
    """Parameters serialise to JSON; onsets fall in the documented window."""
    import json

    rng = np.random.default_rng(0)
    for _ in range(20):
        f = make_fault(name, rng, 500)
        json.dumps(f.record())
        assert 0 <= f.severity <= 1
        assert f.onset == 0 if f.kind == "init" else 125 <= f.onset < 300


@needs_assets
@pytest.mark.slow
@pytest.mark.parametrize("name", FAULTS)
def test_fault_leaves_trajectory_identical_before_onset_and_different_after(walker, name):
    """Same seed with and without the fault: equal up to the onset, then they differ."""
    nominal = walker.run(7, seconds=SECONDS)
    faulted = walker.run(7, seconds=SECONDS, fault=name, onset=ONSET, severity=0.8)
    t0 = faulted.onset
    assert t0 == (0 if name == "init_state" else ONSET)
    assert np.array_equal(nominal.obs[:t0], faulted.obs[:t0])
    assert np.array_equal(nominal.actions[:t0], faulted.actions[:t0])
    n = min(len(nominal.obs), len(faulted.obs))
    assert not np.array_equal(nominal.obs[t0:n], faulted.obs[t0:n])
    assert faulted.step_labels[:t0].sum() == 0 and faulted.step_labels[t0] == 1
    assert faulted.meta["fault_params"]["fault"] == name


OBS_FAULTS = [n for n, c in FAULT_TYPES.items() if c.kind == "observation"]


@needs_assets
@pytest.mark.slow
@pytest.mark.parametrize("name", OBS_FAULTS)
def test_observation_fault_reaches_the_policy_input(walker, name):
    """The sensor part of the policy input equals the truth before onset and not after."""
    from rapt.sim import NO_RANDOMIZATION

    rec = walker.run(2, seconds=SECONDS, fault=name, onset=ONSET, severity=0.8,
                     randomization=NO_RANDOMIZATION)  # fmt: skip
    p, c = rec.policy_obs, rec.obs_clean
    # policy input: gyro*0.25 at 29:32, q - q0 at 37:66, dq*0.05 at 66:95, gravity at 95:98
    seen = np.concatenate([p[:, 29:32] / 0.25, p[:, 37:66], p[:, 66:95] / 0.05, p[:, 95:98]], 1)
    truth = np.concatenate([c[:, 0:3], c[:, 9:38], c[:, 38:67], c[:, 3:6]], 1)
    assert np.allclose(seen[:ONSET], truth[:ONSET], atol=1e-4)
    assert np.abs(seen[ONSET:] - truth[ONSET:]).max() > 1e-3
    # the monitor observation carries the corrupted reading too (what the robot reports)
    assert np.allclose(rec.obs[ONSET:, 9:38], p[ONSET:, 37:66], atol=1e-5)
