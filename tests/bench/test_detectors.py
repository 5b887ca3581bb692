"""The benchmark adapter runs RAPT and the baselines through the one Detector contract."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from rapt.baselines import Detector  # noqa: E402
from rapt.bench.config import BenchConfig  # noqa: E402
from rapt.bench.detectors import make_adapter  # noqa: E402
from rapt.data import Episodes  # noqa: E402
from rapt.data.synthetic import generate_oscillators  # noqa: E402


@pytest.fixture(scope="module")
def sets():
    return {
        "train": generate_oscillators(10, 6.0, seed=1),
        "val": generate_oscillators(3, 6.0, seed=2),
        "calib": generate_oscillators(6, 6.0, seed=3),
        "test": Episodes.concat([generate_oscillators(3, 6.0, seed=4),
                                 generate_oscillators(3, 6.0, "all", seed=5)]),  # fmt: skip
    }


@pytest.mark.parametrize("name", ["rapt_fd", "rapt_recon", "iforest"])
def test_adapter_fits_gates_and_times_every_detector_alike(name, sets):
    """Each detector is a Detector; both variants give one finite-or-inf risk per step, and the
    hybrid (range gate added) alarms at least where the model-only variant does."""
    adapter = make_adapter(name, BenchConfig.quick(max_updates=60)).fit(sets["train"], sets["val"], 0)
    assert isinstance(adapter.det, Detector)
    calib, test = adapter.raw(sets["calib"]), adapter.raw(sets["test"])
    peaks = {}
    for hybrid in (False, True):
        gate = adapter.fit_gate(calib, hybrid=hybrid)
        risks = [adapter.risk(gate, r) for r in test]
        assert [len(r) for r in risks] == list(sets["test"].lengths)
        assert not any(np.isnan(r).any() for r in risks)
        peaks[hybrid] = np.array([np.nan_to_num(r, neginf=-1.0).max() for r in risks])
        lat = adapter.latency(gate, sets["test"][0], 20)
        assert lat["steps"] == 20 and lat["median"] > 0
    assert (peaks[True] >= peaks[False] - 1e-9).all()
