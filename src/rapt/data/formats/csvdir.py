"""A directory of CSV files, one per episode (``episode_00000.csv``), plus ``episodes.json``.

``episodes.json`` holds episode-level data (labels, onsets, faults, dt, metadata). Without it, every
``*.csv`` in the directory is an episode (ordered by the number in its name), labelled nominal.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from rapt._atomic import atomic_path
from rapt.data.episodes import Episodes
from rapt.data.formats._common import dumps, header
from rapt.data.formats._table import episode_columns, episodes_from_tables
from rapt.errors import DataError

INDEX = "episodes.json"
_NUM = re.compile(r"(\d+)")


def write_csv_dir(episodes: Episodes, path: Path) -> None:
    hdr = header(episodes)
    hdr["files"] = [f"episode_{i:05d}.csv" for i in range(len(episodes))]
    with atomic_path(path, is_dir=True) as tmp:
        for i, name in enumerate(hdr["files"]):
            cols = episode_columns(episodes, i)
            names = list(cols)
            mat = np.column_stack([cols[c].astype(np.float64) for c in names])
            with open(tmp / name, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(names)
                # repr-exact floats so a round trip is lossless for float32 data
                w.writerows([[_fmt(v) for v in row] for row in mat])
        (tmp / INDEX).write_text(dumps(hdr))


def _fmt(v: float) -> str:
    return repr(float(v)) if not float(v).is_integer() else str(int(v))


def _sort_key(p: Path) -> tuple[int, str]:
    m = _NUM.findall(p.stem)
    return (int(m[-1]) if m else -1, p.name)


def read_csv_dir(path: Path) -> Episodes:
    index = path / INDEX
    hdr = json.loads(index.read_text()) if index.exists() else {}
    files = [path / f for f in hdr["files"]] if "files" in hdr else sorted(path.glob("*.csv"), key=_sort_key)
    if not files:
        raise DataError(f"{path}: no *.csv episode files in this directory")
    tables = []
    for f in files:
        if not f.exists():
            raise DataError(f"{f}: listed in {index} but missing; restore it or rewrite the index")
        with open(f, newline="") as fh:
            rows = list(csv.reader(fh))
        if len(rows) < 2:
            raise DataError(f"{f}: needs a header row and at least one data row")
        names = rows[0]
        if len(set(names)) != len(names):
            dup = sorted({c for c in names if names.count(c) > 1})
            raise DataError(f"{f}: header repeats column(s) {dup}; give every column its own name")
        if any(len(r) != len(names) for r in rows[1:]):
            bad = next(i for i, r in enumerate(rows[1:], start=2) if len(r) != len(names))
            raise DataError(f"{f}: line {bad} has a different number of fields from the header")
        try:
            mat = np.array(rows[1:], dtype=np.float64)
        except ValueError as exc:
            raise DataError(f"{f}: non-numeric value ({exc}); keep only numbers below the header") from exc
        tables.append({c: mat[:, j] for j, c in enumerate(names)})
    return episodes_from_tables(tables, hdr, [str(f) for f in files], str(path))
