"""Torch-free forward step of the network in numpy, walking the architecture spec.

The layers, their order and their state-dict keys come from :mod:`rapt.model.spec`, the same spec
the torch module, the fused kernel and the ONNX builder read. Weights are read from the
checkpoint's safetensors file with ``safetensors.numpy``. The state (``h``, (B, E)) is owned by
the caller.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rapt.model import spec
from rapt.model.config import ModelConfig
from rapt.model.gaussian import soft_clamp

# one layer of a step: (y, h) -> (y', h'); h changes only in the GRU cell
_Step = Callable[[np.ndarray, np.ndarray], "tuple[np.ndarray, np.ndarray]"]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # tanh form: no overflow for large |x|
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _silu(x: np.ndarray) -> np.ndarray:
    return x * _sigmoid(x)


def _identity(x: np.ndarray) -> np.ndarray:
    return x


_ACTIVATIONS = {"none": _identity, "silu": _silu, "tanh": np.tanh}


def _layer_norm(x: np.ndarray, w: np.ndarray, b: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    mu = x.mean(axis=-1, keepdims=True)
    var = ((x - mu) ** 2).mean(axis=-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * w + b


class NumpyNet:
    """One recurrent step ``(x, h) -> (mu, log_var, h')`` for a batch, float32 throughout."""

    def __init__(self, cfg: ModelConfig, weights: dict[str, np.ndarray]) -> None:
        self.cfg = cfg
        self.arch = spec.Architecture(cfg)
        self._w = weights
        self.matrices: list[np.ndarray] = []
        """The weight matrices transposed to (in, out), in the order a step multiplies them."""
        *layers, head = self.arch.layers
        self._layers = [self._compile(layer) for layer in layers]
        self._head = head
        del self._w  # the compiled layers hold float32 copies

    # ------------------------------------------------------------------ weights per layer kind
    def _f32(self, key: str) -> np.ndarray:
        return np.ascontiguousarray(self._w[key], dtype=np.float32)

    def _linear_t(self, layer: spec.Linear) -> tuple[np.ndarray, np.ndarray]:
        w_t = np.ascontiguousarray(self._f32(layer.weight).T)
        self.matrices.append(w_t)
        return w_t, self._f32(layer.bias)

    def _compile(self, layer: spec.Layer) -> _Step:
        if isinstance(layer, spec.Linear):
            return self._compile_linear(layer)
        if isinstance(layer, spec.LayerNorm):
            w, b, eps = self._f32(layer.weight), self._f32(layer.bias), layer.eps
            return lambda y, h: (_layer_norm(y, w, b, eps), h)
        if isinstance(layer, spec.ResBlock):
            return self._compile_block(layer)
        if isinstance(layer, spec.GRUCell):
            return self._compile_gru(layer)
        raise TypeError(f"no numpy step for layer {layer!r}")

    def _compile_linear(self, layer: spec.Linear) -> _Step:
        w, b = self._linear_t(layer)
        if layer.activation == "none":
            return lambda y, h: (y @ w + b, h)
        act = _ACTIVATIONS[layer.activation]
        return lambda y, h: (act(y @ w + b), h)

    def _compile_block(self, block: spec.ResBlock) -> _Step:
        nw, nb, eps = self._f32(block.norm.weight), self._f32(block.norm.bias), block.norm.eps
        (w1, b1), (w2, b2) = self._linear_t(block.fc1), self._linear_t(block.fc2)
        act1, act2 = _ACTIVATIONS[block.fc1.activation], _ACTIVATIONS[block.fc2.activation]
        if block.residual:
            return lambda y, h: (y + act2(act1(_layer_norm(y, nw, nb, eps) @ w1 + b1) @ w2 + b2), h)
        return lambda y, h: (act2(act1(_layer_norm(y, nw, nb, eps) @ w1 + b1) @ w2 + b2), h)

    def _compile_gru(self, cell: spec.GRUCell) -> _Step:
        e = cell.dim
        w_ih = np.ascontiguousarray(self._f32(cell.weight_ih).T)  # (E, 3E): r, z, n
        w_hh = np.ascontiguousarray(self._f32(cell.weight_hh).T)
        self.matrices += [w_ih, w_hh]
        b_ih, b_hh = self._f32(cell.bias_ih), self._f32(cell.bias_hh)

        def gru(y: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            gi = y @ w_ih + b_ih
            gh = h @ w_hh + b_hh
            r = _sigmoid(gi[:, :e] + gh[:, :e])
            z = _sigmoid(gi[:, e : 2 * e] + gh[:, e : 2 * e])
            n = np.tanh(gi[:, 2 * e :] + r * gh[:, 2 * e :])
            h = (1.0 - z) * n + z * h
            return h, h

        return gru

    # ------------------------------------------------------------------ the step
    def step(self, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x: (B, I) normalised input, h: (B, E). Returns mu (B, D), log_var (B, D), h' (B, E)."""
        y = x
        for layer in self._layers:
            y, h = layer(y, h)
        g = self._head
        d = g.obs_dim
        mu, raw = y[:, :d], y[:, d:]
        lv = soft_clamp(raw, g.logvar_min, g.logvar_max) if g.probabilistic else np.zeros_like(mu)
        return mu.astype(np.float32), lv.astype(np.float32), h.astype(np.float32)
