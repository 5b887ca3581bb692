"""Integrated gradients through the recurrent monitor on synthetic sensor-bias episodes."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.channels import ChannelSchema
from rapt.data.synthetic import generate_oscillators
from rapt.errors import ConfigError
from rapt.explain import SaliencyConfig, detect, integrated_gradients


@pytest.fixture(scope="module")
def bias_detections(dynamics_ckpt):
    eps = generate_oscillators(6, 10.0, "bias", seed=7)
    out = []
    for i in range(len(eps)):
        step = detect(dynamics_ckpt, eps, i)["step"]
        if step is not None and step >= eps.onsets[i]:
            out.append((eps, i, step))
    assert len(out) >= 4, "the monitor should catch most bias episodes after onset"
    return out


def test_attribution_concentrates_on_biased_channel(dynamics_ckpt, bias_detections):
    """The most attributed dimension is the biased sensor in at least 80 % of detections."""
    hits = 0
    for eps, i, step in bias_detections:
        sal = integrated_gradients(dynamics_ckpt, eps.obs[i], eps.actions[i], step)
        top = sal.dimension_stats()[0]["name"]
        hits += top == eps.dim_names[eps.meta[i]["channel"]]
    assert hits >= 0.8 * len(bias_detections)


def test_onset_near_true_fault_onset(dynamics_ckpt, bias_detections):
    """The IG onset lies within 15 steps (0.3 s) of the injected onset."""
    for eps, i, step in bias_detections:
        sal = integrated_gradients(dynamics_ckpt, eps.obs[i], eps.actions[i], step)
        assert abs(sal.onset() - eps.onsets[i]) <= 15, (sal.onset(), eps.onsets[i])


@pytest.mark.parametrize("backend,tol", [("captum", 0.01), ("builtin", 0.05)])
def test_completeness_error_small(dynamics_ckpt, bias_detections, backend, tol):
    """Attributions sum to objective(input) - objective(baseline) within the tolerance."""
    pytest.importorskip("captum") if backend == "captum" else None
    eps, i, step = bias_detections[0]
    sal = integrated_gradients(dynamics_ckpt, eps.obs[i], eps.actions[i], step,
                               SaliencyConfig(backend=backend))
    assert sal.relative_completeness_error < tol
    assert sal.attributions.shape == (201, 16)  # H+1 rows; 12 obs + 4 action columns
    assert np.all(sal.attributions[-1, 12:] == 0)  # the detection-step action feeds nothing


def test_reconstruction_objective_supported(recon_ckpt):
    """A reconstruction monitor gets a map over observations only, with small completeness error."""
    eps = generate_oscillators(1, 6.0, "bias", seed=3)
    sal = integrated_gradients(recon_ckpt, eps.obs[0], None, 250, SaliencyConfig(window=50))
    assert sal.attributions.shape == (51, 12)
    assert sal.relative_completeness_error < 0.01


def test_groups_come_from_the_schema_not_the_names(dynamics_ckpt, bias_detections):
    """Without a declared schema every observation column is ``unknown`` and the action inputs
    ``actions``; a role map passed in gives the groups (and shares) it declares."""
    eps, i, step = bias_detections[0]
    assert dynamics_ckpt.channels is None
    sal = integrated_gradients(dynamics_ckpt, eps.obs[i], eps.actions[i], step,
                               SaliencyConfig(window=50))  # fmt: skip
    d = len(dynamics_ckpt.dim_names)
    assert sal.groups == ["unknown"] * d + ["actions"] * (len(sal.names) - d)
    roles = {n: {"role": "joint_pos", "group": "left_leg"} for n in eps.dim_names if n[0] == "x"}
    declared = ChannelSchema.from_role_map(eps.dim_names, roles, "test role map")
    again = integrated_gradients(dynamics_ckpt, eps.obs[i], eps.actions[i], step,
                                 SaliencyConfig(window=50), channels=declared)  # fmt: skip
    legs = [g for g, n in zip(again.groups, again.names, strict=True) if n[0] == "x"]
    assert legs == ["legs"] * len(roles)
    assert set(again.group_shares()) == {"legs", "unknown", "actions"}
    assert sum(again.group_shares().values()) == pytest.approx(1.0)


def test_config_rejects_bad_values():
    """Invalid settings name the field and value."""
    with pytest.raises(ConfigError, match="onset_fraction=1.5"):
        SaliencyConfig(onset_fraction=1.5)
    with pytest.raises(ConfigError, match="backend='x'"):
        SaliencyConfig(backend="x")
