"""Done when: a G1 episode exported as LowState MCAP goes through 'rapt score' and the annotated
MCAP's verdicts equal scoring the same episode from .npz."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapt.data import Episodes
from rapt.monitor.monitor import Monitor
from rapt.robot_io.mcap_reader import iter_mcap, topic_summary
from rapt.robot_io.writer import ERROR, STALE, read_verdicts

from .conftest import rapt


@pytest.fixture(scope="module")
def exported(g1_nominal, g1_faulted, tmp_path_factory):
    """One nominal and one faulted episode: saved as .npz and exported as MCAP by the CLI."""
    d = tmp_path_factory.mktemp("score")
    Episodes.concat([g1_nominal.select([5]), g1_faulted]).save(d / "eps.npz")
    r = rapt("export-mcap", d / "eps.npz", d / "eps.mcap")
    assert r.returncode == 0, r.stderr
    return d


def _stream_npz(ckpt_dir, npz):
    eps = Episodes.load(npz)
    mon = Monitor.from_checkpoint(ckpt_dir)
    out = []
    for i in range(len(eps)):
        mon.reset()
        out += [mon.step(eps.obs[i][t], eps.actions[i][t]) for t in range(eps.obs[i].shape[0])]
    return eps, out


def test_rapt_score_verdicts_equal_scoring_the_npz(g1_ckpt_dir, exported):
    """Same steps, same alarms, risks and per-dimension scores equal to float32 rounding."""
    out = exported / "annotated.mcap"
    r = rapt(
        "score",
        g1_ckpt_dir,
        exported / "eps.mcap",
        "--mapping",
        "g1",
        "--out",
        out,
        "--json",
        exported / "summary.json",
    )
    assert r.returncode == 0, r.stderr
    eps, ref = _stream_npz(g1_ckpt_dir, exported / "eps.npz")
    got = read_verdicts(out)
    assert got["risk"].shape == (eps.n_steps,)
    ref_anom = np.array([v.is_anomaly for v in ref])
    assert 0 < ref_anom.sum() < ref_anom.size  # both kinds of verdict are compared
    np.testing.assert_array_equal(got["is_anomaly"], ref_anom)
    np.testing.assert_array_equal(got["warmup"], [v.warmup for v in ref])
    np.testing.assert_array_equal(got["step"], [v.t for v in ref])
    np.testing.assert_allclose(got["risk"], [v.risk for v in ref], rtol=1e-4, atol=1e-5)
    for k in ("local", "global", "range"):
        np.testing.assert_allclose(got[k], [v.gates[k] for v in ref], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        got["scores"], np.stack([v.scores for v in ref]), rtol=1e-4, atol=1e-3
    )
    # the faulted episode alarms more than the nominal one
    n0 = eps.obs[0].shape[0]
    assert ref_anom[n0:].mean() > ref_anom[:n0].mean()
    # DiagnosticStatus: ERROR exactly on alarms, one STALE for the gap between the episodes
    lv = got["level"]
    assert (lv == STALE).sum() == 1
    np.testing.assert_array_equal(lv[lv != STALE] == ERROR, ref_anom)
    summary = json.loads((exported / "summary.json").read_text())
    assert summary["segments"] == 2 and summary["gaps"] == 1


def test_annotated_mcap_keeps_the_robot_data(g1_ckpt_dir, exported):
    """The input channels are copied unchanged next to /rapt/verdict, /rapt/status, /diagnostics."""
    out = exported / "annotated2.mcap"
    assert rapt("score", g1_ckpt_dir, exported / "eps.mcap", "-m", "g1", "-o", out).returncode == 0
    src, dst = topic_summary(exported / "eps.mcap"), topic_summary(out)
    for topic, info in src.items():
        assert dst[topic] == info
    assert dst["/rapt/status"]["type"] == "diagnostic_msgs/DiagnosticStatus"
    assert dst["/diagnostics"]["type"] == "diagnostic_msgs/DiagnosticArray"
    first = next(iter_mcap(out, ["/rapt/verdict"]))[3]
    assert len(first.dim_names) == 96 and len(first.scores) == 96


def test_score_without_mapping_says_how(g1_ckpt_dir, exported):
    r = rapt("score", g1_ckpt_dir, exported / "eps.mcap")
    assert r.returncode == 2 and "--mapping g1" in r.stderr
