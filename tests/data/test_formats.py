"""Every episode format round-trips losslessly, and bad files fail with errors that name them."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.data import Episodes
from rapt.errors import DataError

SUFFIXES = [".npz", ".h5", ".parquet", ""]


def _sample(rng) -> Episodes:
    lengths = [7, 12, 5]
    return Episodes(
        obs=[rng.normal(size=(t, 3)).astype(np.float32) for t in lengths],
        dim_names=["q0", "q1", "imu_x"],
        actions=[rng.normal(size=(t, 2)) for t in lengths],
        action_names=["a0", "a1"],
        dt=0.02,
        labels=[0, 1, 1],
        onsets=[-1, 4, -1],
        faults=["none", "bias", "push"],
        step_labels=[np.zeros(7), np.r_[np.zeros(4), np.ones(8)], np.ones(5)],
        extras={"clean": [rng.normal(size=(t, 2, 2)).astype(np.float32) for t in lengths]},
        meta=[{"seed": 1}, {"seed": 2, "bias": 0.3}, {}],
    )


@pytest.mark.parametrize("suffix", SUFFIXES, ids=["npz", "hdf5", "parquet", "csv"])
def test_round_trip_keeps_everything(tmp_path, rng, suffix):
    """Saving and loading gives back identical arrays, names, labels and metadata."""
    eps = _sample(rng)
    path = tmp_path / f"eps{suffix}"
    eps.save(path)
    back = Episodes.load(path)
    assert back.dim_names == eps.dim_names and back.action_names == eps.action_names
    assert back.faults == eps.faults and back.meta == eps.meta and back.dt == eps.dt
    np.testing.assert_array_equal(back.labels, eps.labels)
    np.testing.assert_array_equal(back.onsets, eps.onsets)
    for a, b in zip(eps.obs, back.obs):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(eps.actions, back.actions):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(eps.step_labels, back.step_labels):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(eps.extras["clean"], back.extras["clean"]):
        np.testing.assert_array_equal(a, b)


def test_npz_orders_episodes_by_number_not_string(tmp_path):
    """seq_2 comes before seq_10, as in the published datasets."""
    arrays = {f"seq_{i:d}": np.full((3, 1), i, np.float32) for i in (10, 2, 1)}
    np.savez(tmp_path / "d.npz", dim_names=np.array(["x"]), **arrays)
    eps = Episodes.load(tmp_path / "d.npz")
    assert [int(o[0, 0]) for o in eps.obs] == [1, 2, 10]


def test_published_layout_loads(tmp_path, rng):
    """A file with only seq_/act_/dim_names/labels/onset/fault keys loads with its labels."""
    np.savez(tmp_path / "rel.npz", seq_00000=rng.normal(size=(4, 2)), seq_00001=rng.normal(size=(6, 2)),
             act_00000=rng.normal(size=(4, 1)), act_00001=rng.normal(size=(6, 1)),
             dim_names=np.array(["a", "b"]), labels=np.array([0, 1]), onset=np.array([-1, 2]),
             fault=np.array(["none", "friction"]))
    eps = Episodes.load(tmp_path / "rel.npz")
    assert eps.lengths.tolist() == [4, 6] and eps.faults == ["none", "friction"]
    assert eps.onsets.tolist() == [-1, 2] and eps.action_dim == 1


def test_mismatched_action_length_names_episode():
    with pytest.raises(DataError, match="episode 1 actions have shape"):
        Episodes(obs=[np.zeros((4, 2)), np.zeros((5, 2))], dim_names=["a", "b"],
                 actions=[np.zeros((4, 1)), np.zeros((3, 1))])


def test_inconsistent_dimension_count_is_rejected():
    with pytest.raises(DataError, match="episode 1 obs has D=3"):
        Episodes(obs=[np.zeros((4, 2)), np.zeros((4, 3))], dim_names=["a", "b"])


def test_empty_set_is_rejected():
    with pytest.raises(DataError, match="empty"):
        Episodes(obs=[], dim_names=["a"])


def test_non_finite_training_data_names_step_and_dimension():
    obs = np.zeros((5, 2))
    obs[3, 1] = np.nan
    eps = Episodes(obs=[obs], dim_names=["a", "b"], source="run.npz")
    with pytest.raises(DataError, match=r"run.npz: episode 0 obs .* step 3, dimension 'b'"):
        eps.check_finite()


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".parquet"])
def test_truncated_file_fails_with_its_name(tmp_path, rng, suffix):
    """A file cut in half raises DataError naming the file, not a library traceback."""
    path = tmp_path / f"eps{suffix}"
    _sample(rng).save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=str(path)):
        Episodes.load(path)


def test_unknown_suffix_lists_formats(tmp_path):
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(DataError, match="unknown episode format '.txt'"):
        Episodes.load(tmp_path / "x.txt")


def test_user_csv_directory_without_index_loads(tmp_path):
    """Plain CSV files with a header (and optional action: columns) are episodes."""
    for i, n in enumerate([3, 4]):
        rows = "\n".join(f"{t},{t * 0.1},{-t},{t}" for t in range(n))
        (tmp_path / f"run_{i}.csv").write_text("t,hip,knee,action:hip\n" + rows + "\n")
    eps = Episodes.load(tmp_path)
    assert eps.dim_names == ["hip", "knee"] and eps.action_names == ["hip"]
    assert eps.lengths.tolist() == [3, 4]
