"""Episode file formats, chosen by suffix: ``.npz``, ``.h5``/``.hdf5``, ``.parquet``, or a directory of CSV."""

from __future__ import annotations

import os
from pathlib import Path

from rapt.data.episodes import Episodes
from rapt.errors import DataError

FORMATS = {".npz": "npz", ".h5": "hdf5", ".hdf5": "hdf5", ".parquet": "parquet", ".pq": "parquet"}


def _format_of(path: Path, for_write: bool) -> str:
    if path.suffix.lower() in FORMATS:
        return FORMATS[path.suffix.lower()]
    if path.is_dir() or (for_write and path.suffix == ""):
        return "csv"
    raise DataError(
        f"{path}: unknown episode format {path.suffix!r}; use one of "
        f"{', '.join(sorted(FORMATS))} or a directory of CSV files"
    )


def save_episodes(episodes: Episodes, path: str | os.PathLike) -> Path:
    """Write ``episodes`` atomically to ``path`` in the format its suffix names."""
    path = Path(path)
    fmt = _format_of(path, for_write=True)
    if fmt == "npz":
        from rapt.data.formats.npz import write_npz as write
    elif fmt == "hdf5":
        from rapt.data.formats.hdf5 import write_hdf5 as write
    elif fmt == "parquet":
        from rapt.data.formats.parquet import write_parquet as write
    else:
        from rapt.data.formats.csvdir import write_csv_dir as write
    write(episodes, path)
    return path


def load_episodes(path: str | os.PathLike) -> Episodes:
    """Read episodes from ``path``; errors name the file and the problem."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file or directory")
    fmt = _format_of(path, for_write=False)
    if fmt == "npz":
        from rapt.data.formats.npz import read_npz as read
    elif fmt == "hdf5":
        from rapt.data.formats.hdf5 import read_hdf5 as read
    elif fmt == "parquet":
        from rapt.data.formats.parquet import read_parquet as read
    else:
        from rapt.data.formats.csvdir import read_csv_dir as read
    try:
        return read(path)
    except DataError:
        raise
    except Exception as exc:  # a corrupted or truncated file: name it, keep the cause
        raise DataError(f"{path}: cannot read {fmt} episodes ({type(exc).__name__}: {exc})") from exc
