"""The decision rule's parity suite: every runtime of the monitor step gives the same verdicts.

The numpy monitor calls :func:`rapt.calibrate.rule.decide`; the fused numba step
(``backend="fused"``) runs its own network and a scalar transcription of the rule. Over streamed
nominal and faulted rollouts, both give the same scores and verdicts. (The torch batch monitor,
which also calls ``decide``, is checked against the numpy monitor in test_monitor.py.)

Tolerance: per-dimension scores within 1e-4 absolute in normalised NLL units (float32, different
summation orders and a rational tanh); verdicts (alarm, gate, triggered channels, warm-up) equal.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

pytest.importorskip("numba")

from rapt.calibrate import Calibration, GateConfig, fit_calibration  # noqa: E402
from rapt.checkpoint import Checkpoint  # noqa: E402
from rapt.data.normalize import Normalizer  # noqa: E402
from rapt.data.synthetic import generate_oscillators  # noqa: E402
from rapt.errors import ConfigError  # noqa: E402
from rapt.model import preset  # noqa: E402
from rapt.model.config import ModelConfig  # noqa: E402
from rapt.monitor import BatchMonitor, Monitor, Scorer  # noqa: E402

TOL = 1e-4
VARIANTS = {
    "default": {},
    "no_recurrent": {"recurrent": False},
    "no_residual": {"residual": False},
}
if "probabilistic" in ModelConfig.__dataclass_fields__:  # the fixed-variance ablation
    VARIANTS["no_variance"] = {"probabilistic": False}


@cache
def episodes(n: int, seconds: float, fault: str = "none", seed: int = 0):
    return generate_oscillators(n, seconds, fault, seed=seed)


def random_checkpoint(objective: str, gates: GateConfig | None = None, **overrides) -> Checkpoint:
    """A small random-weight monitor (torch's initialisation), calibrated on nominal rollouts."""
    import torch

    from rapt.model.network import RaptNet

    nominal = episodes(6, 8.0, seed=21)
    calib = episodes(40, 30.0, seed=22)  # 20 minutes: enough to set the CUSUM's interval
    cfg = preset("tiny", nominal.obs_dim, nominal.action_dim, objective=objective, **overrides)
    torch.manual_seed(0)
    net = RaptNet(cfg)
    weights = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    act_norm = Normalizer.fit(nominal.actions) if objective == "forward_dynamics" else None
    ckpt = Checkpoint(cfg, weights, Normalizer.fit(nominal.obs), nominal.dim_names, nominal.dt,
                      act_norm, nominal.action_names)  # fmt: skip
    traces = Scorer(ckpt).score_episodes(calib)
    # a loose operating point (200 false alarms per hour): the parity checks must cover alarms
    cal = fit_calibration(traces, ckpt.dim_names, gates or GateConfig(target_per_hour=200.0),
                          dt=calib.dt)  # fmt: skip
    return ckpt.with_calibration(cal.to_dict())


def monitors(ckpt: Checkpoint) -> tuple[Monitor, Monitor]:
    cal = Calibration.from_dict(ckpt.calibration)
    fused = Monitor(BatchMonitor(Scorer(ckpt), cal), backend="fused")
    ref = Monitor(BatchMonitor(Scorer(ckpt), cal), backend="numpy")
    assert (fused.backend, ref.backend) == ("fused", "numpy")
    return fused, ref


def rollouts():
    """2,000 nominal steps, then a faulted episode of each kind (random onsets)."""
    yield episodes(1, 40.0, seed=5)[0]
    faulted = episodes(5, 8.0, "all", seed=6)
    for i in range(len(faulted)):
        yield faulted[i]


def assert_same_verdict(a, b, where: str) -> None:
    assert a.t == b.t, where
    assert a.is_anomaly == b.is_anomaly, where
    assert a.gate == b.gate and a.warmup == b.warmup and a.data_quality == b.data_quality, where
    assert a.triggered == b.triggered, where
    assert float(np.abs(a.scores - b.scores).max()) <= TOL, (where, a.scores, b.scores)
    close = lambda x, y: x == y or math.isclose(x, y, rel_tol=1e-4, abs_tol=1e-5)  # noqa: E731
    assert close(a.risk, b.risk), (where, a.risk, b.risk)
    for g in ("local", "global", "range", "cusum"):
        assert close(a.gates[g], b.gates[g]), (where, a.gates, b.gates)


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("objective", ["reconstruction", "forward_dynamics"])
def test_streamed_rollouts_match_the_numpy_backend(objective, variant):
    """Every step of long nominal and faulted rollouts: same scores (1e-4) and the same verdicts."""
    ckpt = random_checkpoint(objective, **VARIANTS[variant])
    fused, ref = monitors(ckpt)
    worst, alarms, cusum = 0.0, 0, 0.0
    for k, ep in enumerate(rollouts()):
        fused.reset()
        ref.reset()
        for t in range(ep.length):
            a = fused.step(ep.obs[t], ep.actions[t])
            b = ref.step(ep.obs[t], ep.actions[t])
            assert_same_verdict(a, b, f"{objective}/{variant} rollout {k} step {t}")
            worst = max(worst, float(np.abs(a.scores - b.scores).max()))
            alarms += b.is_anomaly
            cusum = max(cusum, b.gates["cusum"])
    assert worst < TOL and alarms > 0  # the comparison covered alarms too
    assert cusum > 0.1  # and the evidence-accumulation gate in action


def test_persistence_latching_and_clear_match():
    """k-of-n persistence, latching and clear() run inside the kernel as in the numpy monitor."""
    gates = GateConfig(mode="envelope", warmup_steps=3, persistence_k=2, persistence_n=4, latch=True)
    ckpt = random_checkpoint("forward_dynamics", gates)
    fused, ref = monitors(ckpt)
    ep = episodes(1, 8.0, "all", seed=8)[0]  # first alarm after the onset at 191
    latched = False
    for t in range(ep.length):
        if t in (260, 330):
            fused.clear()
            ref.clear()
        a, b = fused.step(ep.obs[t], ep.actions[t]), ref.step(ep.obs[t], ep.actions[t])
        assert_same_verdict(a, b, f"step {t}")
        latched |= b.is_anomaly and b.risk <= 1.0
    assert latched  # an alarm was held by the latch at least once


@pytest.mark.parametrize("use_range", [False, True])
def test_global_mean_aggregation_matches(use_range):
    """With the per-dimension gates off (the ablation's global-mean aggregation) both agree."""
    ckpt = random_checkpoint("forward_dynamics", GateConfig(use_local=False, use_range=use_range))
    fused, ref = monitors(ckpt)
    ep = episodes(1, 8.0, "all", seed=8)[0]
    for t in range(ep.length):
        a, b = fused.step(ep.obs[t], ep.actions[t]), ref.step(ep.obs[t], ep.actions[t])
        assert_same_verdict(a, b, f"step {t}")
        assert b.gates["local"] <= 0.0  # no per-dimension gate contributes


def test_bad_input_is_flagged_and_leaves_the_state_untouched():
    """NaN, Inf, wrong length, missing action and an overflowing obs: flagged as by numpy, and the
    following steps score as if the bad step had never happened."""
    ckpt = random_checkpoint("forward_dynamics")
    ep = episodes(1, 4.0, seed=9)[0]
    obs, act = ep.obs, ep.actions
    bad = {
        12: (np.where(np.arange(obs.shape[1]) == 2, np.nan, obs[12]), act[12]),
        20: (obs[20], np.full_like(act[20], np.inf)),
        28: (obs[28][:-1], act[28]),
        36: (obs[36], None),
        44: (np.full_like(obs[44], 3e38), act[44]),
        52: ("garbage", act[52]),
    }
    fused, ref = monitors(ckpt)
    clean, _ = monitors(ckpt)  # never sees the bad steps
    for t in range(80):
        o, a = bad.get(t, (obs[t], act[t]))
        vf, vr = fused.step(o, a), ref.step(o, a)
        if t in bad:
            assert vf.is_anomaly and vf.data_quality and vf.gate == "data_quality"
            assert vf.data_quality == vr.data_quality and vf.risk == vr.risk == np.inf
            assert vf.t == vr.t
            continue
        assert_same_verdict(vf, vr, f"step {t}")
        vc = clean.step(obs[t], act[t])
        np.testing.assert_array_equal(vf.scores, vc.scores)
        assert vf.risk == vc.risk and vf.t == vc.t
    assert "numeric range" in ref.step(np.full_like(obs[0], 3e38), act[0]).data_quality


def test_inputs_of_any_layout_and_dtype_score_alike():
    """float64, float32, (1, D), lists, read-only and strided views: the same verdicts."""
    ckpt = random_checkpoint("forward_dynamics")
    ep = episodes(1, 2.0, seed=10)[0]
    fused, ref = monitors(ckpt)
    wide = np.repeat(ep.obs, 2, axis=1)  # wide[:, ::2] is a strided view of obs
    for t in range(ep.length):
        o64, a64 = ep.obs[t].astype(np.float64), ep.actions[t].astype(np.float64)
        ro = o64.astype(np.float32)
        ro.setflags(write=False)
        forms = [o64, o64.astype(np.float32), o64[None], o64.tolist(), ro, wide[t, ::2]]
        o = forms[t % len(forms)]
        a = a64.tolist() if t % 3 == 0 else a64
        assert_same_verdict(fused.step(o, a), ref.step(o, a), f"step {t}")


def test_reset_and_warm_up_at_construction_keep_the_state_clean():
    """Construction (JIT warm-up) leaves the state zero; reset() starts over like a new monitor."""
    ckpt = random_checkpoint("forward_dynamics")
    ep = episodes(1, 3.0, seed=12)[0]
    fused, _ = monitors(ckpt)
    st = fused._batch.state
    assert st.t[0] == 0 and not st.has_pred[0] and not st.h.any() and not st.pred_mu.any()
    first = [fused.step(ep.obs[t], ep.actions[t]) for t in range(60)]
    fused.reset()
    again = [fused.step(ep.obs[t], ep.actions[t]) for t in range(60)]
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.scores, b.scores)
        assert (a.t, a.risk, a.is_anomaly) == (b.t, b.risk, b.is_anomaly)


def test_good_steps_take_the_kernel():
    """With backend='fused' a good step never runs the numpy step."""
    ckpt = random_checkpoint("reconstruction")
    fused, _ = monitors(ckpt)

    def boom(*_a, **_k):
        raise AssertionError("numpy step called")

    fused._batch.step = boom
    ep = episodes(1, 1.0, seed=13)[0]
    for t in range(ep.length):
        assert fused.step(ep.obs[t]).data_quality is None
    assert "numpy step called" in fused.step(np.full(ep.obs.shape[1], np.nan)).data_quality


def test_backend_argument(monkeypatch, tmp_path):
    import rapt.monitor.monitor as mm

    monkeypatch.delenv("RAPT_MONITOR_BACKEND", raising=False)
    ckpt = random_checkpoint("reconstruction")
    path = ckpt.save(tmp_path / "ck")
    assert Monitor.from_checkpoint(path).backend == "fused"  # auto, numba installed
    assert Monitor.from_checkpoint(path, backend="numpy").backend == "numpy"
    with pytest.raises(ConfigError, match="backend='cuda'"):
        Monitor.from_checkpoint(path, backend="cuda")
    monkeypatch.setenv("RAPT_MONITOR_BACKEND", "numpy")
    assert Monitor.from_checkpoint(path).backend == "numpy"
    assert Monitor.from_checkpoint(path, backend="fused").backend == "fused"  # explicit wins
    monkeypatch.setenv("RAPT_MONITOR_BACKEND", "fast")
    with pytest.raises(ConfigError, match="RAPT_MONITOR_BACKEND"):
        Monitor.from_checkpoint(path)
    monkeypatch.delenv("RAPT_MONITOR_BACKEND")
    monkeypatch.setattr(mm, "_numba_available", lambda: False)
    with pytest.raises(ConfigError, match=r"pip install 'rapt-monitor\[fast\]'"):
        Monitor.from_checkpoint(path, backend="fused")
    assert Monitor.from_checkpoint(path).backend == "numpy"  # auto falls back


def test_fused_backend_refuses_an_onnx_model(tmp_path):
    from rapt.export import export_onnx

    onnx_path = export_onnx(random_checkpoint("reconstruction"), tmp_path / "m.onnx")
    assert Monitor.from_checkpoint(onnx_path).backend == "onnxruntime"
    with pytest.raises(ConfigError, match="checkpoint directory"):
        Monitor.from_checkpoint(onnx_path, backend="fused")


def test_runtime_imports_and_steps_without_numba(tmp_path):
    """With numba made unimportable the monitor loads on numpy; asking for fused says the fix."""
    import subprocess
    import sys

    path = random_checkpoint("reconstruction").save(tmp_path / "ck")
    code = f"""
import sys
sys.modules['numba'] = None  # any 'import numba' now raises ImportError
from rapt.errors import ConfigError
from rapt.monitor import Monitor
m = Monitor.from_checkpoint({str(path)!r})
v = m.step([0.0] * len(m.dim_names))
try:
    Monitor.from_checkpoint({str(path)!r}, backend='fused')
except ConfigError as exc:
    print(m.backend, v.data_quality, exc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("numpy None") and "rapt-monitor[fast]" in out.stdout
