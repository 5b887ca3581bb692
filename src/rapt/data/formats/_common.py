"""Helpers shared by the file formats: episode-level metadata as one JSON document."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from rapt.data.episodes import Episodes

FORMAT_VERSION = 1


def header(episodes: Episodes) -> dict[str, Any]:
    """Everything that is not a per-step array, JSON-serialisable."""
    return {
        "format": "rapt-episodes",
        "version": FORMAT_VERSION,
        "dim_names": episodes.dim_names,
        "action_names": episodes.action_names,
        "dt": episodes.dt,
        "labels": episodes.labels.tolist(),
        "onsets": episodes.onsets.tolist(),
        "faults": episodes.faults,
        "meta": episodes.meta,
        "has_step_labels": episodes.step_labels is not None,
        "extras": {k: [list(v[0].shape[1:]), str(v[0].dtype)] for k, v in episodes.extras.items()},
        "channels": None if episodes.channels is None else episodes.channels.to_dict(),
    }


def channels_from(hdr: dict[str, Any], where: str):
    """The declared channel schema in a file header, or None."""
    if not hdr.get("channels"):
        return None
    from rapt.channels import ChannelSchema

    return ChannelSchema.from_dict(hdr["channels"], where=f"{where}: header channels")


def dumps(obj: Any) -> str:
    return json.dumps(obj, default=_jsonable)


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"metadata value {x!r} of type {type(x).__name__} is not JSON-serialisable")
