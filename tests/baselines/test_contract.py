"""Every registered baseline, and RAPT itself, keeps the fit/score/stream contract (quick configs)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rapt.baselines import REGISTRY, Detector, StreamScorer, detector_class, make_detector
from rapt.baselines.rapt_detector import RaptDetector, RaptDetectorConfig
from rapt.data import Episodes
from rapt.data.synthetic import generate_oscillators
from rapt.errors import ConfigError, DataError, NotFittedError

NAMES = sorted(REGISTRY)
ALL = [*NAMES, "rapt"]


def build(name: str):
    """A detector with its quick budget: a registered baseline, or RAPT (reconstruction: the
    contract's episodes carry no actions)."""
    if name == "rapt":
        return RaptDetector(RaptDetectorConfig.quick(objective="reconstruction"))
    return make_detector(name, quick=True)


@pytest.fixture(scope="module")
def train() -> Episodes:
    return generate_oscillators(12, 6.0, seed=11)


@pytest.fixture(scope="module")
def episodes() -> Episodes:
    """Three episodes of different lengths, one shorter than every window."""
    full = generate_oscillators(2, 3.0, "all", seed=12)
    short = full.obs[1][:3]
    return Episodes(obs=[full.obs[0], full.obs[1][:77], short], dim_names=full.dim_names)


@pytest.fixture(scope="module", params=ALL)
def fitted(request, train):
    return build(request.param).fit(train, seed=0)


def test_registry_names_the_four_baselines_of_the_paper():
    assert set(REGISTRY) == {"iforest", "deepsvdd", "lstm_vae", "patchad"}


@pytest.mark.parametrize("name", NAMES)
def test_each_detector_has_one_frozen_config_with_a_quick_budget(name):
    cls = detector_class(name)
    cfg = cls.config_class()
    assert dataclasses.is_dataclass(cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.lr = 1.0  # type: ignore[misc]
    det = make_detector(name, quick=True)
    assert det.config == cls.config_class.quick() and det.name == name
    assert isinstance(det, Detector)


def test_scores_are_finite_and_one_array_per_episode(fitted, episodes):
    scores = fitted.score(episodes)
    assert len(scores) == len(episodes)
    for s, o in zip(scores, episodes.obs):
        assert s.shape == (len(o),) and s.dtype == np.float64
        assert np.isfinite(s).all()


def test_scores_are_causal(fitted, episodes):
    """Changing the observations after step t leaves the scores up to t unchanged."""
    t = 40
    alone = Episodes(obs=[episodes.obs[0]], dim_names=episodes.dim_names)  # the same batch layout
    before = fitted.score(alone)[0]
    obs = episodes.obs[0].copy()
    obs[t + 1 :] += np.random.default_rng(0).normal(0, 3.0, obs[t + 1 :].shape).astype(np.float32)
    after = fitted.score(Episodes(obs=[obs], dim_names=episodes.dim_names))[0]
    np.testing.assert_allclose(after[: t + 1], before[: t + 1], rtol=1e-6, atol=1e-9)
    assert not np.allclose(after[t + 1 :], before[t + 1 :])


def test_stream_gives_the_batch_score_at_every_step(fitted, episodes):
    batch = fitted.score(episodes)
    stream = fitted.stream()
    assert isinstance(stream, StreamScorer)
    for obs, expected in zip(episodes.obs, batch):
        stream.reset()
        got = np.array([stream.step(o.astype(np.float64), None) for o in obs])
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())


def test_two_streams_do_not_share_state(fitted, episodes):
    a, b = fitted.stream(), fitted.stream()
    obs = episodes.obs[0][:20]
    first = [a.step(o) for o in obs]
    b.step(episodes.obs[1][0])
    a.reset()
    assert [a.step(o) for o in obs] == pytest.approx(first, rel=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_the_same_seed_gives_the_same_scores(name, train, episodes):
    one = build(name).fit(train, seed=3).score(episodes)
    two = build(name).fit(train, seed=3).score(episodes)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", ALL)
def test_scoring_before_fit_says_to_fit(name, episodes):
    det = build(name)
    with pytest.raises(NotFittedError, match=r"not fitted: call fit\(\) first"):
        det.score(episodes)
    with pytest.raises(NotFittedError, match=r"not fitted: call fit\(\) first"):
        det.stream()


@pytest.mark.parametrize("name", ALL)
def test_fitted_attributes_end_in_underscore_and_are_set_only_by_fit(name, train):
    """Before fit no attribute ends in '_'; fit sets dim_names_, history_ and the model's."""
    det = build(name)
    assert isinstance(det, Detector)
    public = lambda d: {k for k in vars(d) if k.endswith("_") and not k.startswith("_")}  # noqa: E731
    assert public(det) == set() and not det.is_fitted and "not fitted" in repr(det)
    det.fit(train, seed=0)
    expected = {"dim_names_", "history_", *getattr(det, "_fitted_attrs", ("checkpoint_",))}
    assert expected <= public(det)
    assert det.is_fitted and det.dim_names_ == train.dim_names and "not fitted" not in repr(det)
    assert not any(k in vars(det) for k in ("net", "norm", "center", "forest", "history"))


def test_an_unknown_name_lists_the_known_ones():
    with pytest.raises(ConfigError, match="'nope'.*iforest.*patchad"):
        make_detector("nope")


def test_an_unknown_config_field_is_named():
    with pytest.raises(ConfigError, match="'n_trees'.*n_estimators"):
        make_detector("iforest", n_trees=3)
    assert make_detector("iforest", quick=True, n_estimators=7).config.n_estimators == 7


def test_invalid_config_values_are_rejected():
    with pytest.raises(ConfigError, match="window"):
        make_detector("patchad", window=30)
    with pytest.raises(ConfigError, match="updates"):
        make_detector("deepsvdd", updates=-1)


def test_scoring_another_layout_is_a_data_error(fitted, episodes):
    wrong = Episodes(obs=[episodes.obs[0][:, :5]], dim_names=[f"d{i}" for i in range(5)])
    with pytest.raises(DataError, match="D=5"):
        fitted.score(wrong)


def test_training_on_faulted_episodes_is_refused(train):
    faulted = generate_oscillators(2, 2.0, "bias", seed=1)
    with pytest.raises(DataError, match="nominal"):
        make_detector("iforest", quick=True).fit(Episodes.concat([train, faulted]))


@pytest.mark.parametrize(
    ("name", "field"),
    [
        ("iforest", "score_chunk"),
        ("deepsvdd", "score_chunk"),
        ("lstm_vae", "score_steps"),
        ("patchad", "score_chunk"),
    ],
)
def test_scoring_in_small_pieces_gives_the_same_scores(name, field, train, episodes):
    whole = make_detector(name, quick=True).fit(train, seed=1).score(episodes)
    pieces = make_detector(name, quick=True, **{field: 7}).fit(train, seed=1).score(episodes)
    for a, b in zip(whole, pieces):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-7)


def test_importing_the_baselines_loads_neither_torch_nor_scikit_learn():
    import subprocess
    import sys

    code = (
        "import sys; from rapt.baselines import ScoreGate, make_detector;"
        "[make_detector(n) for n in ('iforest', 'deepsvdd', 'lstm_vae', 'patchad')];"
        "print('torch' in sys.modules, 'sklearn' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
