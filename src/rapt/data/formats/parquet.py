"""Parquet: one row per step (``episode``, ``t``, named columns); episode data in schema metadata.

Tables written by other tools load too: every numeric column that is not ``episode``/``t`` is an
observation, ``action:<name>`` columns are actions and ``step_label`` per-step labels.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rapt._atomic import atomic_path
from rapt._deps import require
from rapt.data.episodes import Episodes
from rapt.data.formats._common import dumps, header
from rapt.data.formats._table import (
    episode_columns,
    episode_from_columns,
    extras_from_columns,
    split_columns,
)
from rapt.errors import DataError

_KEY = b"rapt"


def write_parquet(episodes: Episodes, path: Path) -> None:
    pa = require("pyarrow", extra="io", purpose="Parquet episode files")
    pq = require("pyarrow.parquet", extra="io", purpose="Parquet episode files")
    parts = []
    for i in range(len(episodes)):
        cols = episode_columns(episodes, i)
        cols = {"episode": np.full(len(cols["t"]), i, np.int64), **cols}
        parts.append(cols)
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    table = pa.table(merged).replace_schema_metadata({_KEY: dumps(header(episodes)).encode()})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_parquet(path: Path) -> Episodes:
    pq = require("pyarrow.parquet", extra="io", purpose="Parquet episode files")
    table = pq.read_table(path)
    if "episode" not in table.column_names:
        raise DataError(f"{path}: column 'episode' is missing; add the episode index of each row")
    meta = table.schema.metadata or {}
    hdr = json.loads(meta[_KEY]) if _KEY in meta else None
    data = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    ep_ids = data["episode"]
    ids = np.unique(ep_ids)
    obs_names, act_names = split_columns(list(data), str(path))
    if hdr is not None:
        obs_names, act_names = hdr["dim_names"], hdr["action_names"] or []
    order = np.argsort(ep_ids, kind="stable")
    bounds = np.searchsorted(ep_ids[order], ids, side="left").tolist() + [len(order)]
    per_ep = [{k: v[order[a:b]] for k, v in data.items()} for a, b in zip(bounds[:-1], bounds[1:])]
    obs, act, lab = zip(*(episode_from_columns(c, obs_names, act_names, str(path)) for c in per_ep))
    hdr = hdr or {}
    return Episodes(
        obs=list(obs),
        dim_names=obs_names,
        actions=list(act) if act_names else None,
        action_names=act_names or None,
        dt=hdr.get("dt", 0.02),
        labels=hdr.get("labels"),
        onsets=hdr.get("onsets"),
        faults=hdr.get("faults"),
        step_labels=list(lab) if lab[0] is not None else None,
        extras=extras_from_columns(per_ep, hdr.get("extras", {})),
        meta=hdr.get("meta"),
        source=str(path),
    )
