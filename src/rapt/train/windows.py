"""Training windows drawn from ragged episodes, with burn-in masks."""

from __future__ import annotations

import numpy as np


class WindowSampler:
    """Draw (inputs, targets, loss mask) batches from normalised episodes.

    Reconstruction: inputs z_t, targets z_t. Forward dynamics: inputs [z_t, za_t] for t < T-1,
    targets z_{t+1}. Episodes shorter than a window are used whole and padded with a zero mask.
    """

    def __init__(self, z_obs: list[np.ndarray], z_act: list[np.ndarray] | None, dynamics: bool,
                 window: int, burn_in: int, start_fraction: float) -> None:
        self.dynamics = dynamics
        if dynamics:
            assert z_act is not None
            self.inputs = [np.concatenate([o[:-1], a[:-1]], axis=1) for o, a in zip(z_obs, z_act)]
            self.targets = [o[1:] for o in z_obs]
        else:
            self.inputs, self.targets = list(z_obs), list(z_obs)
        keep = [i for i, x in enumerate(self.inputs) if len(x) > 0]
        self.inputs = [self.inputs[i] for i in keep]
        self.targets = [self.targets[i] for i in keep]
        self.lengths = np.array([len(x) for x in self.inputs])
        self.window, self.burn_in, self.start_fraction = window, burn_in, start_fraction
        # sample episodes in proportion to their length: every step is equally likely
        self.p = self.lengths / self.lengths.sum()

    def sample(self, rng: np.random.Generator, batch: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        span = self.burn_in + self.window
        in_dim, out_dim = self.inputs[0].shape[1], self.targets[0].shape[1]
        x = np.zeros((batch, span, in_dim), np.float32)
        y = np.zeros((batch, span, out_dim), np.float32)
        m = np.zeros((batch, span), np.float32)
        eps = rng.choice(len(self.inputs), size=batch, p=self.p)
        for b, e in enumerate(eps):
            n = self.lengths[e]
            at_start = rng.random() < self.start_fraction or n <= span
            s = 0 if at_start else int(rng.integers(0, n - span + 1))
            k = min(span, n - s)
            x[b, :k], y[b, :k] = self.inputs[e][s : s + k], self.targets[e][s : s + k]
            m[b, :k] = 1.0
            if s > 0:
                m[b, : self.burn_in] = 0.0
        return x, y, m
