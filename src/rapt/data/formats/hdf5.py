"""HDF5: one group per episode under ``/episodes``, episode-level data in a JSON attribute."""

from __future__ import annotations

import json
from pathlib import Path

from rapt._atomic import atomic_path
from rapt._deps import require
from rapt.data.episodes import Episodes
from rapt.data.formats._common import channels_from, dumps, header
from rapt.errors import DataError


def write_hdf5(episodes: Episodes, path: Path) -> None:
    h5py = require("h5py", extra="io", purpose="HDF5 episode files")
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["rapt_header"] = dumps(header(episodes))
        root = f.create_group("episodes")
        for i, ep in enumerate(episodes):
            g = root.create_group(f"{i:05d}")
            g.create_dataset("obs", data=ep.obs, compression="gzip")
            if ep.actions is not None:
                g.create_dataset("actions", data=ep.actions, compression="gzip")
            if ep.step_labels is not None:
                g.create_dataset("step_labels", data=ep.step_labels)
            for k, x in ep.extras.items():
                g.create_dataset(f"extras/{k}", data=x, compression="gzip")


def read_hdf5(path: Path) -> Episodes:
    h5py = require("h5py", extra="io", purpose="HDF5 episode files")
    with h5py.File(path, "r") as f:
        if "rapt_header" not in f.attrs or "episodes" not in f:
            raise DataError(
                f"{path}: not a rapt episode file (missing attribute 'rapt_header' or group "
                "'episodes'); write it with Episodes.save or convert it first"
            )
        hdr = json.loads(f.attrs["rapt_header"])
        groups = sorted(f["episodes"].keys(), key=int)
        eps = [f["episodes"][g] for g in groups]
        for g, e in zip(groups, eps):
            if "obs" not in e:
                raise DataError(f"{path}: episode group {g!r} has no 'obs' dataset")
        return Episodes(
            obs=[e["obs"][()] for e in eps],
            dim_names=hdr["dim_names"],
            actions=[e["actions"][()] for e in eps] if hdr["action_names"] is not None else None,
            action_names=hdr["action_names"],
            dt=hdr["dt"],
            labels=hdr["labels"],
            onsets=hdr["onsets"],
            faults=hdr["faults"],
            step_labels=[e["step_labels"][()] for e in eps] if hdr["has_step_labels"] else None,
            extras={k: [e["extras"][k][()] for e in eps] for k in hdr["extras"]},
            meta=hdr["meta"],
            source=str(path),
            channels=channels_from(hdr, str(path)),
        )
