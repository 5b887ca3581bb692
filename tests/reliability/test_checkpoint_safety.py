"""Checkpoints: tampering is detected, pickle is never run, interrupted writes leave no artefact."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rapt._atomic import atomic_path
from rapt.checkpoint import SCHEMA_VERSION, Checkpoint
from rapt.errors import CheckpointError, DataError
from rapt.monitor import Monitor


@pytest.fixture
def ckpt_copy(tiny_dir, tmp_path) -> Path:
    return Path(shutil.copytree(tiny_dir, tmp_path / "ckpt"))


def _rehash(path: Path, name: str) -> None:
    """Rewrite manifest.json so that ``name`` matches again (what an attacker would do)."""
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["files"][name] = hashlib.sha256((path / name).read_bytes()).hexdigest()
    (path / "manifest.json").write_text(json.dumps(manifest))


class _Payload:
    """Unpickling this creates the marker file: proof that pickle ran."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_untouched_checkpoint_loads_and_monitors(ckpt_copy, tiny_episodes):
    """The control case: a copied checkpoint loads and scores."""
    assert Checkpoint.load(ckpt_copy).dim_names == tiny_episodes.dim_names
    assert np.isfinite(Monitor.from_checkpoint(ckpt_copy).step(tiny_episodes[0].obs[0]).risk)


@pytest.mark.parametrize("name", ["weights.safetensors", "config.json", "calibration.json"])
@pytest.mark.parametrize("where", [0.0, 0.5, 1.0])
def test_flipped_byte_fails_the_sha256_check(ckpt_copy, name, where):
    """One flipped bit anywhere in a listed file gives CheckpointError naming the file and SHA-256."""
    f = ckpt_copy / name
    data = bytearray(f.read_bytes())
    data[min(int(where * len(data)), len(data) - 1)] ^= 0x01
    f.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="SHA-256") as info:
        Checkpoint.load(ckpt_copy)
    assert str(f) in str(info.value)


def test_pickle_renamed_to_safetensors_is_refused_and_never_unpickled(ckpt_copy, tmp_path):
    """A pickle with a matching manifest is rejected as 'not a valid safetensors file', unrun."""
    marker = tmp_path / "pickle_ran"
    payload = pickle.dumps({"w": _Payload(str(marker))})
    pickle.loads(payload)  # the payload works: unpickling does create the marker ...
    assert marker.exists()
    marker.unlink()
    (ckpt_copy / "weights.safetensors").write_bytes(payload)
    _rehash(ckpt_copy, "weights.safetensors")
    with pytest.raises(CheckpointError, match="not a valid safetensors file") as info:
        Checkpoint.load(ckpt_copy)
    assert "weights.safetensors" in str(info.value)
    assert not marker.exists()  # ... and loading the checkpoint did not unpickle it


def test_torch_zip_checkpoint_renamed_to_safetensors_is_refused(ckpt_copy, tmp_path):
    """A torch.save file (zip + pickle) in place of the weights is refused the same way."""
    import torch

    marker = tmp_path / "torch_pickle_ran"
    torch.save({"w": _Payload(str(marker))}, ckpt_copy / "weights.safetensors")
    _rehash(ckpt_copy, "weights.safetensors")
    with pytest.raises(CheckpointError, match="not a valid safetensors file"):
        Checkpoint.load(ckpt_copy)
    assert not marker.exists()


@pytest.mark.parametrize("version", [SCHEMA_VERSION + 1, 0, None, "1"])
def test_unknown_schema_version_is_refused(ckpt_copy, version):
    """A manifest of another schema version names the version and the fix."""
    manifest = json.loads((ckpt_copy / "manifest.json").read_text())
    manifest["schema_version"] = version
    (ckpt_copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="schema version") as info:
        Checkpoint.load(ckpt_copy)
    assert repr(version) in str(info.value) and "upgrade" in str(info.value)


@pytest.mark.parametrize("name", ["weights.safetensors", "config.json", "manifest.json"])
def test_truncated_or_missing_file_is_a_clear_error(ckpt_copy, name):
    """Half a file, or none, never loads."""
    f = ckpt_copy / name
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(CheckpointError):
        Checkpoint.load(ckpt_copy)
    f.unlink()
    with pytest.raises(CheckpointError, match="missing"):
        Checkpoint.load(ckpt_copy)


def test_file_not_listed_in_the_manifest_is_refused(ckpt_copy):
    """calibration.json dropped in after the fact (not in the manifest) is not trusted."""
    manifest = json.loads((ckpt_copy / "manifest.json").read_text())
    del manifest["files"]["calibration.json"]
    (ckpt_copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="not listed in manifest.json"):
        Checkpoint.load(ckpt_copy)


def test_manifest_of_the_wrong_type_is_a_checkpoint_error(ckpt_copy):
    """A manifest that is JSON but not an object gives CheckpointError, not AttributeError."""
    for bad in ("[]", '{"schema_version": 1, "files": ["config.json"]}'):
        (ckpt_copy / "manifest.json").write_text(bad)
        with pytest.raises(CheckpointError, match="manifest.json"):
            Checkpoint.load(ckpt_copy)


# ---------------------------------------------------------------- interrupted writes
class _Crash(Exception):
    pass


def test_interrupted_checkpoint_save_keeps_the_old_checkpoint(tiny_ckpt, tmp_path, monkeypatch):
    """A crash while writing leaves the previous checkpoint loadable and no temporary behind."""
    path = tiny_ckpt.save(tmp_path / "ckpt")
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    import safetensors.numpy

    def crash(*args, **kwargs):
        raise _Crash("power cut")

    monkeypatch.setattr(safetensors.numpy, "save_file", crash)
    changed = replace(tiny_ckpt, dt=2 * tiny_ckpt.dt)
    with pytest.raises(_Crash):
        changed.save(path)
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt"]
    Checkpoint.load(path)


def test_interrupted_first_save_leaves_nothing_that_loads(tiny_ckpt, tmp_path):
    """An exception inside atomic_path for a new directory leaves no directory at all."""
    target = tmp_path / "new"
    with pytest.raises(_Crash):
        with atomic_path(target, is_dir=True) as tmp:
            (tmp / "config.json").write_text("{}")
            raise _Crash
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(CheckpointError):
        Checkpoint.load(target)


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".parquet", ""])
def test_interrupted_dataset_write_keeps_the_old_file(tiny_episodes, tmp_path, suffix):
    """A crash halfway through a dataset write leaves the old file intact and no temporary."""
    path = tiny_episodes.select([0]).save(tmp_path / f"eps{suffix}")
    old = path.read_bytes() if path.is_file() else sorted(p.read_bytes() for p in path.iterdir())
    with pytest.raises(_Crash):
        with atomic_path(path, is_dir=not suffix) as tmp:
            tiny_episodes.save(tmp)  # a complete, different file ...
            raise _Crash  # ... that is never renamed into place
    new = path.read_bytes() if path.is_file() else sorted(p.read_bytes() for p in path.iterdir())
    assert new == old and [p.name for p in tmp_path.iterdir()] == [path.name]
    from rapt.data import Episodes

    assert len(Episodes.load(path)) == 1


def test_partial_file_written_in_place_would_not_load(tiny_episodes, tmp_path):
    """Control for the tests above: the half-written temporary itself is not loadable."""
    path = tiny_episodes.save(tmp_path / "eps.npz")
    path.write_bytes(path.read_bytes()[:100])
    from rapt.data import Episodes

    with pytest.raises(DataError):
        Episodes.load(path)


def test_no_stray_temporaries_after_many_saves(tiny_ckpt, tmp_path):
    """Overwriting a checkpoint repeatedly leaves exactly the checkpoint in its folder."""
    for _ in range(3):
        tiny_ckpt.save(tmp_path / "ckpt")
    assert os.listdir(tmp_path) == ["ckpt"]


@pytest.mark.parametrize("name", ["manifest.json", "config.json", "weights.safetensors"])
def test_random_damage_to_any_file_is_only_ever_a_checkpoint_error(tiny_dir, tmp_path, name):
    """Hypothesis overwrites bytes of one file: load raises CheckpointError or loads, never else."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    blob = (Path(tiny_dir) / name).read_bytes()

    @settings(
        max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True
    )
    @given(
        edits=st.lists(
            st.tuples(st.integers(0, len(blob) - 1), st.integers(0, 255)), min_size=1, max_size=6
        ),
        cut=st.booleans(),
    )
    def run(edits, cut):
        path = tmp_path / "fz"
        shutil.rmtree(path, ignore_errors=True)
        shutil.copytree(tiny_dir, path)
        data = bytearray(blob)
        for at, byte in edits:
            data[at] = byte
        if cut:
            data = data[: edits[0][0]]
        (path / name).write_bytes(bytes(data))
        try:
            Checkpoint.load(path)
        except CheckpointError as exc:
            assert str(path) in str(exc)

    run()
