"""One in-memory type for a set of ragged episodes of multivariate robot time series.

Layout (N episodes, episode i has T_i steps):

    obs[i]          (T_i, D) float32   the monitored observation, physical units
    actions[i]      (T_i, A) float32   action applied after seeing obs[i][t] (optional)
    step_labels[i]  (T_i,)   int8      1 where a fault is active (optional)
    extras[k][i]    (T_i, ...)         any other per-step array (policy input, clean obs, ...)
    labels          (N,)     int64     0 nominal, 1 anomalous
    onsets          (N,)     int64     fault onset step, -1 when none or unknown
    faults          (N,)     str       fault name, "none" for nominal
    meta            (N,)     dict      JSON-serialisable per-episode metadata
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rapt.channels import ChannelSchema
from rapt.errors import DataError

NOMINAL = "none"


@dataclass(frozen=True)
class Episode:
    """A view of one episode of an :class:`Episodes` set."""

    obs: np.ndarray
    actions: np.ndarray | None
    label: int
    onset: int
    fault: str
    step_labels: np.ndarray | None
    extras: dict[str, np.ndarray]
    meta: dict[str, Any]

    @property
    def length(self) -> int:
        return int(self.obs.shape[0])


@dataclass
class Episodes:
    """A set of ragged episodes sharing one observation (and action) layout."""

    obs: list[np.ndarray]
    dim_names: list[str]
    actions: list[np.ndarray] | None = None
    action_names: list[str] | None = None
    dt: float = 0.02
    labels: np.ndarray | None = None
    onsets: np.ndarray | None = None
    faults: list[str] | None = None
    step_labels: list[np.ndarray] | None = None
    extras: dict[str, list[np.ndarray]] = field(default_factory=dict)
    meta: list[dict[str, Any]] | None = None
    source: str = "<memory>"
    """Where the set came from, quoted in error messages."""
    channels: ChannelSchema | None = None
    """What each observation channel is (roles, joints, declared envelope), when declared."""

    def __post_init__(self) -> None:
        n = len(self.obs)
        self.obs = [np.asarray(o, dtype=np.float32) for o in self.obs]
        self.dim_names = [str(d) for d in self.dim_names]
        if self.actions is not None:
            self.actions = [np.asarray(a, dtype=np.float32) for a in self.actions]
            if self.action_names is None and n:
                self.action_names = [f"a{j}" for j in range(self.actions[0].shape[-1])]
        if self.action_names is not None:
            self.action_names = [str(a) for a in self.action_names]
        self.labels = (
            np.zeros(n, np.int64) if self.labels is None else np.asarray(self.labels, np.int64)
        )
        self.onsets = (
            np.full(n, -1, np.int64) if self.onsets is None else np.asarray(self.onsets, np.int64)
        )
        if self.faults is None:
            self.faults = [NOMINAL if lab == 0 else "unknown" for lab in self.labels]
        self.faults = [str(f) for f in self.faults]
        if self.step_labels is not None:
            self.step_labels = [np.asarray(s, dtype=np.int8) for s in self.step_labels]
        self.extras = {k: [np.asarray(x) for x in v] for k, v in self.extras.items()}
        self.meta = [dict(m) for m in self.meta] if self.meta is not None else [{} for _ in range(n)]
        self.dt = float(self.dt)
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise :class:`DataError` naming the source, episode and problem."""
        src = self.source
        n = len(self.obs)
        if n == 0:
            raise DataError(f"{src}: the episode set is empty; give at least one episode")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise DataError(f"{src}: dt={self.dt!r} must be a positive number of seconds")
        d = len(self.dim_names)
        if d == 0:
            raise DataError(f"{src}: no observation dimensions (dim_names is empty); name at least one")
        for i, o in enumerate(self.obs):
            if o.ndim != 2:
                raise DataError(f"{src}: episode {i} obs has shape {o.shape}; expected (T, D)")
            if o.shape[1] != d:
                raise DataError(
                    f"{src}: episode {i} obs has D={o.shape[1]} but dim_names has {d} names "
                    f"(episode 0 has D={self.obs[0].shape[1]}); all episodes must share one layout"
                )
            if o.shape[0] == 0:
                raise DataError(f"{src}: episode {i} has no steps; drop it or record it again")
        if len(set(self.dim_names)) != d:
            dup = sorted({x for x in self.dim_names if self.dim_names.count(x) > 1})
            raise DataError(f"{src}: duplicate dim_names {dup}; names must be unique")
        for name, arr in (("labels", self.labels), ("onsets", self.onsets)):
            if arr.shape != (n,):
                raise DataError(f"{src}: {name} has shape {arr.shape}; expected ({n},)")
        if len(self.faults) != n or len(self.meta) != n:
            raise DataError(f"{src}: faults/meta must have one entry per episode ({n})")
        bad = sorted(set(np.unique(self.labels).tolist()) - {0, 1})
        if bad:
            raise DataError(f"{src}: labels must be 0 (nominal) or 1 (anomalous), found {bad}")
        for i, (o, t0) in enumerate(zip(self.obs, self.onsets)):
            if t0 >= o.shape[0] or t0 < -1:
                raise DataError(
                    f"{src}: episode {i} onset {t0} is outside 0..{o.shape[0] - 1}; "
                    "use -1 for an unknown onset"
                )
        if self.actions is not None:
            if len(self.actions) != n:
                raise DataError(f"{src}: {len(self.actions)} action arrays for {n} episodes")
            a_dim = len(self.action_names or [])
            for i, (o, a) in enumerate(zip(self.obs, self.actions)):
                if a.ndim != 2 or a.shape[0] != o.shape[0]:
                    raise DataError(
                        f"{src}: episode {i} actions have shape {a.shape} but obs has "
                        f"{o.shape[0]} steps; actions must be (T, A) with the same T"
                    )
                if a.shape[1] != a_dim:
                    raise DataError(
                        f"{src}: episode {i} actions have A={a.shape[1]} but action_names has "
                        f"{a_dim} names"
                    )
        if self.step_labels is not None:
            for i, (o, s) in enumerate(zip(self.obs, self.step_labels)):
                if s.shape != (o.shape[0],):
                    raise DataError(
                        f"{src}: episode {i} step_labels have shape {s.shape}; "
                        f"expected ({o.shape[0]},)"
                    )
        for k, arrs in self.extras.items():
            if len(arrs) != n or any(x.shape[:1] != o.shape[:1] for x, o in zip(arrs, self.obs)):
                raise DataError(f"{src}: extra {k!r} must hold one (T_i, ...) array per episode")

    def check_finite(self) -> None:
        """Raise if any observation or action is NaN/Inf (required for training data)."""
        for kind, arrs in (("obs", self.obs), ("actions", self.actions or [])):
            for i, x in enumerate(arrs):
                bad = ~np.isfinite(x)
                if bad.any():
                    t, j = np.argwhere(bad)[0]
                    names = self.dim_names if kind == "obs" else (self.action_names or [])
                    raise DataError(
                        f"{self.source}: episode {i} {kind} has {int(bad.sum())} non-finite values "
                        f"(first at step {t}, dimension {names[j]!r}); clean or drop the episode "
                        "before training"
                    )

    # ------------------------------------------------------------------ views
    def __len__(self) -> int:
        return len(self.obs)

    def __getitem__(self, i: int) -> Episode:
        return Episode(
            obs=self.obs[i],
            actions=None if self.actions is None else self.actions[i],
            label=int(self.labels[i]),
            onset=int(self.onsets[i]),
            fault=self.faults[i],
            step_labels=None if self.step_labels is None else self.step_labels[i],
            extras={k: v[i] for k, v in self.extras.items()},
            meta=self.meta[i],
        )

    @property
    def lengths(self) -> np.ndarray:
        return np.array([o.shape[0] for o in self.obs], dtype=np.int64)

    @property
    def n_steps(self) -> int:
        return int(self.lengths.sum())

    @property
    def obs_dim(self) -> int:
        return len(self.dim_names)

    @property
    def action_dim(self) -> int:
        return 0 if self.action_names is None else len(self.action_names)

    def step_label_arrays(self) -> list[np.ndarray]:
        """Per-step labels; derived from label and onset where none were recorded."""
        if self.step_labels is not None:
            return self.step_labels
        out = []
        for o, lab, t0 in zip(self.obs, self.labels, self.onsets):
            s = np.zeros(o.shape[0], np.int8)
            if lab:
                s[max(int(t0), 0) :] = 1
            out.append(s)
        return out

    def select(self, indices: Sequence[int] | np.ndarray) -> Episodes:
        """A new set holding the chosen episodes, in the given order."""
        idx = [int(i) for i in np.asarray(indices).reshape(-1)]
        if not idx:
            raise DataError(f"{self.source}: selection is empty")
        pick = lambda xs: [xs[i] for i in idx]  # noqa: E731
        return Episodes(
            obs=pick(self.obs),
            dim_names=list(self.dim_names),
            actions=None if self.actions is None else pick(self.actions),
            action_names=self.action_names,
            dt=self.dt,
            labels=self.labels[idx],
            onsets=self.onsets[idx],
            faults=pick(self.faults),
            step_labels=None if self.step_labels is None else pick(self.step_labels),
            extras={k: pick(v) for k, v in self.extras.items()},
            meta=pick(self.meta),
            source=self.source,
            channels=self.channels,
        )

    def nominal(self) -> Episodes:
        return self.select(np.flatnonzero(self.labels == 0))

    def anomalous(self) -> Episodes:
        return self.select(np.flatnonzero(self.labels == 1))

    @staticmethod
    def concat(sets: Sequence[Episodes]) -> Episodes:
        """Join sets with the same layout (dim names, action names, dt)."""
        if not sets:
            raise DataError("concat: no episode sets given")
        first = sets[0]
        for s in sets[1:]:
            if s.dim_names != first.dim_names or s.action_names != first.action_names:
                raise DataError(
                    f"concat: {s.source} has a different layout from {first.source} "
                    "(dim_names or action_names differ)"
                )
            if abs(s.dt - first.dt) > 1e-9:
                raise DataError(f"concat: dt {s.dt} of {s.source} != dt {first.dt} of {first.source}")
        has_act = all(s.actions is not None for s in sets)
        has_sl = any(s.step_labels is not None for s in sets)
        keys = set.intersection(*(set(s.extras) for s in sets))
        return Episodes(
            obs=[o for s in sets for o in s.obs],
            dim_names=list(first.dim_names),
            actions=[a for s in sets for a in s.actions] if has_act else None,  # type: ignore[union-attr]
            action_names=first.action_names if has_act else None,
            dt=first.dt,
            labels=np.concatenate([s.labels for s in sets]),
            onsets=np.concatenate([s.onsets for s in sets]),
            faults=[f for s in sets for f in s.faults],
            step_labels=[x for s in sets for x in s.step_label_arrays()] if has_sl else None,
            extras={k: [x for s in sets for x in s.extras[k]] for k in sorted(keys)},
            meta=[m for s in sets for m in s.meta],
            source=first.source,
            channels=first.channels,
        )

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path``; the format follows the suffix (see :mod:`rapt.data.formats`)."""
        from rapt.data.formats import save_episodes

        return save_episodes(self, path)

    @staticmethod
    def load(path: str | os.PathLike) -> Episodes:
        """Read a file or CSV directory written by rapt or laid out like the published datasets."""
        from rapt.data.formats import load_episodes

        return load_episodes(path)
