"""The paper's baseline detectors (Isolation Forest, Deep SVDD, LSTM-VAE, PatchAD) behind one
fit/score/stream contract (which RAPT itself keeps too: :class:`RaptDetector`), and the shared
threshold gate they are evaluated with.

    det = make_detector("lstm_vae").fit(nominal_train)
    gate = ScoreGate.fit(det.score(nominal_calib), nominal_calib.obs, hybrid=True)
    risk = [gate.episode_risk(s, o) for s, o in zip(det.score(test), test.obs)]
"""

from rapt.baselines.base import Detector, StreamScorer
from rapt.baselines.gate import ScoreGate
from rapt.baselines.rapt_detector import RaptDetector, RaptDetectorConfig
from rapt.baselines.registry import REGISTRY, detector_class, make_detector

__all__ = ["REGISTRY", "Detector", "RaptDetector", "RaptDetectorConfig", "ScoreGate", "StreamScorer",
           "detector_class", "make_detector"]  # fmt: skip
