"""The monitor is safe on the control thread while another thread scores offline or runs torch."""

from __future__ import annotations

import threading
import time

import numpy as np

from rapt.calibrate import Calibration
from rapt.monitor import BatchMonitor, Monitor, Scorer


def _stream(mon: Monitor, episodes, repeats: int) -> list[np.ndarray]:
    out = []
    for _ in range(repeats):
        for ep in episodes:
            mon.reset()
            out.append(np.stack([np.append(v.scores, v.risk) for v in map(mon.step, ep.obs)]))
    return out


def test_streaming_while_another_thread_scores_offline_and_runs_torch(tiny_ckpt, tiny_episodes):
    """Scores and risks streamed under concurrent load are bit-identical to single-threaded ones."""
    import torch

    eps = tiny_episodes.select(range(3))
    scorer = Scorer(tiny_ckpt)
    mon = Monitor(BatchMonitor(scorer, Calibration.from_dict(tiny_ckpt.calibration)))
    expected = _stream(mon, eps, 1)
    offline_expected = scorer.score_episodes(eps)

    stop = threading.Event()
    errors: list[BaseException] = []
    offline_results = []

    def background():  # diagnosis-like work sharing the monitor's own Scorer, plus torch
        try:
            a = torch.randn(256, 256, generator=torch.Generator().manual_seed(0))
            while not stop.is_set():
                offline_results.append(scorer.score_episodes(eps))
                for _ in range(5):
                    a = torch.tanh(a @ a.T / 256.0)
        except BaseException as exc:  # noqa: BLE001 - reported to the main thread below
            errors.append(exc)

    worker = threading.Thread(target=background, daemon=True)
    worker.start()
    try:
        # keep the control thread streaming until the background has finished real work
        streamed = _stream(mon, eps, 3)
        deadline = time.monotonic() + 120
        while not offline_results and not errors and time.monotonic() < deadline:
            streamed += _stream(mon, eps, 1)
    finally:
        stop.set()
        worker.join(timeout=60)
    assert not errors, errors
    assert offline_results, "the background thread never completed a pass"
    for k, got in enumerate(streamed):
        np.testing.assert_array_equal(got, expected[k % len(expected)])
    for result in offline_results:
        for (s, _, v), (s0, _, v0) in zip(result, offline_expected, strict=True):
            np.testing.assert_array_equal(s, s0)
            np.testing.assert_array_equal(v, v0)
