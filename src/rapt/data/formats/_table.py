"""Episodes as one long table (one row per step), shared by the Parquet and CSV formats.

Columns: ``episode``, ``t``, one per observation name, ``action:<name>`` per action,
``step_label`` when per-step labels exist and ``extra:<key>:<j>`` per flattened extra.
"""

from __future__ import annotations

import numpy as np

from rapt.data.episodes import Episodes
from rapt.data.formats._common import channels_from
from rapt.errors import DataError

Columns = dict[str, np.ndarray]

ACTION = "action:"
EXTRA = "extra:"
STEP_LABEL = "step_label"
RESERVED = {"episode", "t", STEP_LABEL}


def episode_columns(episodes: Episodes, i: int) -> dict[str, np.ndarray]:
    """The columns of episode ``i`` (without the ``episode`` column)."""
    ep = episodes[i]
    cols: dict[str, np.ndarray] = {"t": np.arange(ep.length, dtype=np.int64)}
    for j, name in enumerate(episodes.dim_names):
        cols[name] = ep.obs[:, j]
    if ep.actions is not None:
        for j, name in enumerate(episodes.action_names or []):
            cols[ACTION + name] = ep.actions[:, j]
    if ep.step_labels is not None:
        cols[STEP_LABEL] = ep.step_labels
    for k, x in ep.extras.items():
        flat = x.reshape(x.shape[0], -1)
        for j in range(flat.shape[1]):
            cols[f"{EXTRA}{k}:{j}"] = flat[:, j]
    return cols


def split_columns(names: list[str], source: str) -> tuple[list[str], list[str]]:
    """Observation and action column names of a table written by rapt or by a user."""
    obs = [c for c in names if c not in RESERVED and not c.startswith((ACTION, EXTRA))]
    act = [c[len(ACTION) :] for c in names if c.startswith(ACTION)]
    if not obs:
        raise DataError(f"{source}: no observation columns (found only {names})")
    return obs, act


def episode_from_columns(
    cols: dict[str, np.ndarray], obs_names: list[str], act_names: list[str], source: str
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """obs (T, D), actions (T, A) or None, step labels (T,) or None from named columns."""
    if "t" in cols:
        t = np.asarray(cols["t"])
        if t.size > 1 and np.any(np.diff(t) <= 0):
            order = np.argsort(t, kind="stable")
            if np.any(np.diff(t[order]) == 0):
                raise DataError(f"{source}: column 't' repeats a step; each step must appear once")
            cols = {k: np.asarray(v)[order] for k, v in cols.items()}
    try:
        obs = np.stack([np.asarray(cols[c], dtype=np.float32) for c in obs_names], axis=1)
        act = (
            np.stack([np.asarray(cols[ACTION + c], dtype=np.float32) for c in act_names], axis=1)
            if act_names
            else None
        )
    except (ValueError, TypeError) as exc:
        raise DataError(f"{source}: a column is not numeric ({exc}); keep only numbers") from exc
    lab = np.asarray(cols[STEP_LABEL], dtype=np.int8) if STEP_LABEL in cols else None
    return obs, act, lab


def extras_from_columns(
    cols: list[dict[str, np.ndarray]], spec: dict[str, list]
) -> dict[str, list[np.ndarray]]:
    out: dict[str, list[np.ndarray]] = {}
    for k, (shape, dtype) in spec.items():
        width = int(np.prod(shape)) if shape else 1
        out[k] = [
            np.stack([c[f"{EXTRA}{k}:{j}"] for j in range(width)], axis=1)
            .astype(dtype)
            .reshape(-1, *shape)
            for c in cols
        ]
    return out


def episodes_from_tables(tables: list[Columns], hdr: dict, sources: list[str], source: str) -> Episodes:
    """Build the set from per-episode column tables, using the rapt header where there is one."""
    obs_names, act_names = split_columns(list(tables[0]), sources[0])
    if hdr:
        obs_names, act_names = hdr["dim_names"], hdr["action_names"] or []
    parts = [episode_from_columns(t, obs_names, act_names, s) for t, s in zip(tables, sources)]
    obs, act, lab = zip(*parts)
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
        extras=extras_from_columns(tables, hdr.get("extras", {})),
        meta=hdr.get("meta"),
        channels=channels_from(hdr, str(source)),
        source=source,
    )
