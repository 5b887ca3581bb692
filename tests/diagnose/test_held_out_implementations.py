"""Second implementations of the fault categories: every other one may be trained on, the rest stay
out of every training set and are scored as their own row."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapt.diagnose.evaluate import (
    evaluate_split,
    is_held_out_implementation,
    is_held_out_variant,
    is_second_implementation,
    training_split,
)
from rapt.diagnose.library import Split, save_split
from rapt.diagnose.taxonomy import SIM_FAULT_TO_CAUSE
from rapt.sim.faults import ALT_FAULTS, FAULTS, make_fault


def _rows(names, seed=0):
    """Library rows as `rapt diagnose library` writes them, with the records make_fault gives."""
    rng = np.random.default_rng(seed)
    out = []
    for n in names:
        fp = make_fault(n, rng, 500).record()
        out.append({"fault": n, "label": SIM_FAULT_TO_CAUSE[n], "fault_params": fp})
    return out


def _split(rows, seed=0) -> Split:
    """One rubric score per cause that points at the label, plus noise (a model can train on
    it, the rubric ranks from it)."""
    rng = np.random.default_rng(seed)
    causes = sorted(set(SIM_FAULT_TO_CAUSE.values()))
    X = rng.normal(0, 0.3, (len(rows), len(causes))).astype(np.float32)
    for i, r in enumerate(rows):
        X[i, causes.index(r["label"])] += 3.0
    return Split(X, [f"rubric_{c}" for c in causes], [r["label"] for r in rows], rows)


def test_the_diagnosis_knows_every_second_implementation_the_simulator_has():
    """The diagnosis layer keeps its own list (it may not import the simulator): it must name
    exactly the simulator's second implementations, each with its category's cause."""
    from rapt.diagnose.evaluate import held_out_implementations, second_implementations
    from rapt.diagnose.taxonomy import SIM_ALTERNATIVE_TO_CAUSE, TRAINABLE_ALTERNATIVES

    assert second_implementations() == frozenset(ALT_FAULTS)
    # every other one in the registry's order, from the first, may be trained on
    assert TRAINABLE_ALTERNATIVES == frozenset(list(ALT_FAULTS)[::2])
    assert held_out_implementations() == frozenset(list(ALT_FAULTS)[1::2])
    from rapt.sim.faults import ALT_FAULT_TYPES

    for name, cls in ALT_FAULT_TYPES.items():
        assert SIM_ALTERNATIVE_TO_CAUSE[name] == SIM_FAULT_TO_CAUSE[cls.category]


def test_filter_finds_every_second_implementation_and_no_standard_fault():
    """By name or by a recorded implementation; none of the 15 standard faults, at any sampled
    parameters, counts as one; held out are exactly the ones not trainable."""
    from rapt.diagnose.taxonomy import TRAINABLE_ALTERNATIVES

    for row in _rows(list(ALT_FAULTS) * 5):
        held = row["fault"] not in TRAINABLE_ALTERNATIVES
        for form in (row, row["fault_params"], {"fault_params": row["fault_params"]}):
            assert is_second_implementation(form)
            assert is_held_out_implementation(form) is held
    for row in _rows(list(FAULTS) * 5):
        assert not is_second_implementation(row) and not is_held_out_implementation(row)
        assert not is_held_out_implementation(row["fault_params"])
    assert not is_held_out_implementation(None) and not is_held_out_implementation({})
    assert is_held_out_implementation({"fault": "x", "fault_params": {"implementation": "y"}})


@pytest.mark.parametrize("keep_variants", [False, True])
@pytest.mark.parametrize("implementations", [True, False])
def test_training_split_never_holds_a_held_out_implementation(keep_variants, implementations):
    """With or without the held-out variants, no held-out implementation is trained on; the
    trainable ones only when asked; the standard rows that are not variants all stay."""
    from rapt.diagnose.taxonomy import TRAINABLE_ALTERNATIVES

    rows = _rows(list(FAULTS) * 4 + list(ALT_FAULTS) * 4, seed=1)
    tr, removed = training_split(_split(rows), keep_variants, implementations)
    held = set(ALT_FAULTS) - TRAINABLE_ALTERNATIVES
    assert not any(r["fault"] in held for r in tr.rows)
    trained = {r["fault"] for r in tr.rows} & TRAINABLE_ALTERNATIVES
    assert trained == (TRAINABLE_ALTERNATIVES if implementations else set())
    dropped = len(held) if implementations else len(ALT_FAULTS)
    assert removed["implementations"] == 4 * dropped
    kept = [r for r in rows if (r["fault"] in FAULTS or (implementations and r["fault"] in
                                                         TRAINABLE_ALTERNATIVES))
            and (keep_variants or not is_held_out_variant(r["fault_params"]))]  # fmt: skip
    assert len(tr) == len(kept) and tr.X.shape[0] == len(tr.labels)


def test_cli_train_on_a_library_with_second_implementations_leaves_the_held_out_ones_out(tmp_path):
    """`rapt diagnose train` on train and val splits that hold second implementations: the model's
    record counts the held-out ones as removed and lists the standard faults and the trainable
    implementations as trained on."""
    from typer.testing import CliRunner

    from rapt.cli.main import app

    lib = tmp_path / "lib"
    rows = _rows(["sensor_noise", "frozen_sensor", "push", "obs_swap"] * 8
                 + ["sensor_noise_spikes", "sensor_bias_imu", "push_arm", "obs_swap_policy"] * 5,
                 seed=2)  # fmt: skip
    for r in rows:  # no held-out variants, so every standard row is trainable
        r["fault_params"]["severity"] = 0.5
        r["fault_params"].pop("joints", None)
    save_split(lib, "train-1", _split(rows, seed=3))
    save_split(lib, "val-1", _split(rows, seed=4))
    out = tmp_path / "model"
    res = CliRunner().invoke(app, ["diagnose", "train", "--library", str(lib), "--out", str(out),
                                   "--train", "train-*", "--val", "val-*", "--max-iter", "10",
                                   "--keep-variants"])  # fmt: skip
    assert res.exit_code == 0, res.output
    info = json.loads((out / "model.json").read_text())["info"]
    assert info["n_train"] == 42 and info["n_val"] == 42
    assert info["removed"]["implementations"] == 10  # sensor_bias_imu, obs_swap_policy
    assert set(info["train_faults"]) == {"sensor_noise", "frozen_sensor", "push", "obs_swap",
                                         "sensor_noise_spikes", "push_arm"}  # fmt: skip
    assert sum(info["train_counts"].values()) == 42


def test_evaluate_scores_the_implementations_as_their_own_row(tmp_path):
    """--variants implementations scores exactly the held-out second implementations, per fault
    name, and trained_implementations the others; standard and held_out hold none of them."""
    from rapt.diagnose.taxonomy import TRAINABLE_ALTERNATIVES

    lib = tmp_path / "lib"
    rows = _rows(list(FAULTS) * 3 + list(ALT_FAULTS) * 2, seed=5)
    save_split(lib, "test-1", _split(rows))
    impl = evaluate_split(lib, "test-*", variants="implementations")
    held = set(ALT_FAULTS) - TRAINABLE_ALTERNATIVES
    assert impl["rubric"]["n"] == 2 * len(held)
    assert set(impl["by_fault"]["rubric"]) == held
    assert all(v["n"] == 2 for v in impl["by_fault"]["rubric"].values())
    seen = evaluate_split(lib, "test-*", variants="trained_implementations")
    assert set(seen["by_fault"]["rubric"]) == TRAINABLE_ALTERNATIVES
    std = evaluate_split(lib, "test-*", variants="standard")
    held = evaluate_split(lib, "test-*", variants="held_out")
    assert not set(std["by_fault"]["rubric"]) & set(ALT_FAULTS)
    assert not set(held["by_fault"]["rubric"]) & set(ALT_FAULTS)
    assert std["rubric"]["n"] + held["rubric"]["n"] == 3 * len(FAULTS)


def test_library_built_from_episodes_records_the_implementation_for_the_filter(
    dynamics_ckpt, tmp_path
):
    """`rapt diagnose library`'s build_split on episodes whose faults are second implementations
    keeps the fault name and parameters in each row, so the training filter finds them."""
    from rapt.data.synthetic import generate_oscillators
    from rapt.diagnose.library import build_split

    eps = generate_oscillators(8, 10.0, "all", seed=4)
    alt = {"bias": "sensor_bias_imu", "freeze": "obs_swap_policy"}  # two held-out ones
    for i, f in enumerate(eps.faults):
        if f in alt:
            eps.faults[i] = alt[f]
            eps.meta[i]["fault_params"] = {"fault": alt[f], "implementation": "test"}
    src = tmp_path / "eps.npz"
    eps.save(src)
    s = build_split(tmp_path / "lib", "train", dynamics_ckpt, [src])
    found = [r for r in s.rows if r["fault"] in alt.values()]
    assert found, "the monitor detected none of the renamed faults"
    assert all(is_held_out_implementation(r) for r in found)
    tr, removed = training_split(s, keep_variants=True)
    assert removed["implementations"] == len(found)
    assert not any(r["fault"] in alt.values() for r in tr.rows)
    assert all(r["label"] == SIM_FAULT_TO_CAUSE[r["fault"]] for r in s.rows)
