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
from rapt.data.formats._table import episode_columns, episodes_from_tables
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
    order = np.argsort(ep_ids, kind="stable")
    bounds = np.searchsorted(ep_ids[order], ids, side="left").tolist() + [len(order)]
    per_ep = [{k: v[order[a:b]] for k, v in data.items()} for a, b in zip(bounds[:-1], bounds[1:])]
    return episodes_from_tables(per_ep, hdr or {}, [str(path)] * len(per_ep), str(path))
