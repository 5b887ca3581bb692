"""Offline-classifier accuracy on labelled, detected faulted episodes.

``python -m rapt.diagnose.evaluate CHECKPOINT EPISODES`` prints top-1 / top-3 and the confusion
(true class -> top-1 class) over the episodes the monitor detects at or after the fault onset.
"""

from __future__ import annotations

import collections
import json
import sys
from typing import Any

from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.diagnose.offline import offline_rank
from rapt.diagnose.taxonomy import SIM_FAULT_TO_CAUSE
from rapt.explain.evidence import build_evidence, detect


def offline_accuracy(ckpt: Checkpoint, episodes: Episodes) -> dict[str, Any]:
    """top1, top3, n and confusion {true_key: {predicted_key: count}}."""
    conf: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    top1 = top3 = n = 0
    for i in range(len(episodes)):
        ep = episodes[i]
        want = SIM_FAULT_TO_CAUSE.get(ep.fault)
        if want is None:
            continue
        step = detect(ckpt, episodes, i)["step"]
        if step is None or step < ep.onset:
            continue
        keys = [r["key"] for r in offline_rank(build_evidence(ckpt, episodes, i))]
        n, top1, top3 = n + 1, top1 + (keys[0] == want), top3 + (want in keys)
        conf[want][keys[0]] += 1
    return {"n": n, "top1": top1 / max(n, 1), "top3": top3 / max(n, 1),
            "confusion": {k: dict(v) for k, v in conf.items()}}


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m rapt.diagnose.evaluate CHECKPOINT EPISODES")
    print(json.dumps(offline_accuracy(Checkpoint.load(sys.argv[1]), Episodes.load(sys.argv[2])),
                     indent=1))
