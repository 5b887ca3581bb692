"""``.npz`` in the layout of the published RAPT datasets.

Keys: ``seq_00000`` (T, D) obs, ``act_00000`` (T, A) actions, ``dim_names``, ``labels``, ``onset``,
``fault``; rapt adds ``lab_00000`` per-step labels, ``x_<name>__00000`` extras, ``action_names``,
``dt`` and ``header`` (JSON). Episodes are ordered by their number, never by key string, and files
are read without pickle.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from rapt._atomic import atomic_path
from rapt.data.episodes import Episodes
from rapt.data.formats._common import channels_from, dumps, header
from rapt.errors import DataError

_SEQ = re.compile(r"^seq_(\d+)$")


def write_npz(episodes: Episodes, path: Path) -> None:
    arrays: dict[str, np.ndarray] = {
        "dim_names": np.array(episodes.dim_names, dtype=str),
        "labels": episodes.labels,
        "onset": episodes.onsets,
        "fault": np.array(episodes.faults, dtype=str),
        "dt": np.array(episodes.dt),
        "header": np.array(dumps(header(episodes))),
    }
    if episodes.action_names is not None:
        arrays["action_names"] = np.array(episodes.action_names, dtype=str)
    for i, ep in enumerate(episodes):
        arrays[f"seq_{i:05d}"] = ep.obs
        if ep.actions is not None:
            arrays[f"act_{i:05d}"] = ep.actions
        if episodes.step_labels is not None:
            arrays[f"lab_{i:05d}"] = ep.step_labels
        for k, x in ep.extras.items():
            arrays[f"x_{k}__{i:05d}"] = x
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def read_npz(path: Path) -> Episodes:
    with np.load(path, allow_pickle=False) as z:
        keys = set(z.files)
        numbered = {int(m.group(1)): m.group(1) for k in keys if (m := _SEQ.match(k))}
        numbers = sorted(numbered)
        if not numbers:
            raise DataError(f"{path}: no 'seq_00000'-style observation keys; found {sorted(keys)[:8]}")
        if len(numbers) != sum(1 for k in keys if _SEQ.match(k)):
            raise DataError(f"{path}: two observation keys share an episode number (e.g. seq_1, seq_01)")
        key = lambda prefix, n: f"{prefix}_{numbered[n]}"  # noqa: E731
        if "dim_names" not in keys:
            raise DataError(f"{path}: key 'dim_names' is missing; add the observation names")
        hdr = json.loads(str(z["header"])) if "header" in keys else {}
        obs = [z[key("seq", n)] for n in numbers]
        has_act = all(key("act", n) in keys for n in numbers)
        if not has_act and any(key("act", n) in keys for n in numbers):
            missing = [key("act", n) for n in numbers if key("act", n) not in keys][:3]
            raise DataError(f"{path}: some episodes have actions and some do not (missing {missing})")
        actions = [z[key("act", n)] for n in numbers] if has_act else None
        action_names = [str(x) for x in z["action_names"]] if "action_names" in keys else None
        has_lab = all(key("lab", n) in keys for n in numbers)
        extras = {
            name: [z[f"x_{name}__{numbered[n]}"] for n in numbers]
            for name in hdr.get("extras", {})
        }
        n_ep = len(numbers)
        labels = z["labels"] if "labels" in keys else None
        onsets = z["onset"] if "onset" in keys else None
        faults = [str(f) for f in z["fault"]] if "fault" in keys else None
        for name, arr in (("labels", labels), ("onset", onsets), ("fault", faults)):
            if arr is not None and len(arr) != n_ep:
                raise DataError(f"{path}: key {name!r} has {len(arr)} entries for {n_ep} episodes")
        return Episodes(
            obs=obs,
            dim_names=[str(x) for x in z["dim_names"]],
            actions=actions,
            action_names=action_names,
            dt=float(z["dt"]) if "dt" in keys else float(hdr.get("dt", 0.02)),
            labels=labels,
            onsets=onsets,
            faults=faults,
            step_labels=[z[key("lab", n)] for n in numbers] if has_lab else None,
            extras=extras,
            meta=hdr.get("meta"),
            channels=channels_from(hdr, str(path)),
            source=str(path),
        )
