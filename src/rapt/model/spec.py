"""The network's architecture as data: one layer list, one table of parameter names and shapes.

Every backend reads this spec instead of keeping its own copy of the network: the torch module
(:class:`rapt.model.network.RaptNet`) is built from it and checks its state dict against it, the
numpy runtime (:class:`rapt.monitor.runtime.NumpyNet`) and the ONNX builder
(:mod:`rapt.export.onnx_graph`) walk :attr:`Architecture.layers`, the fused kernel's packer
(:func:`rapt.monitor.fused.pack_weights`) walks :attr:`Architecture.params`, and
:func:`rapt.model.config.parameter_count` sums it. The state-dict key strings appear here only.

One step, batch B (``x`` the normalised input (B, I), ``h`` the recurrent state (B, E))::

    layers                     params (state-dict key: shape)
    Linear  inp                inp.weight (E, I), inp.bias (E,)
    ResBlock enc.i  x n        enc.i.norm.{weight,bias} (E,), enc.i.fc{1,2}.weight (E, E), .bias (E,)
    GRUCell gru                gru.weight_ih_l0 (3E, E), gru.weight_hh_l0 (3E, E), gru.bias_{ih,hh}_l0 (3E,)
      or Linear bridge, tanh   bridge.weight (E, E), bridge.bias (E,)          (recurrent=False)
    Linear  to_latent, silu    to_latent.weight (L, E), to_latent.bias (L,)
    Linear  from_latent        from_latent.weight (E, L), from_latent.bias (E,)
    ResBlock dec.i  x n        as the encoder
    LayerNorm out_norm         out_norm.weight (E,), out_norm.bias (E,)
    Linear  head               head.weight (2D, E), head.bias (2D,)
    GaussianHead               split into mu (D), raw log-variance (D); soft clamps

The parameter order is the torch state dict's (registration order), which is also the order the
fused kernel reads the weights in. Torch-free: the deploy runtime imports it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Literal

from rapt.errors import CheckpointError

if TYPE_CHECKING:
    from rapt.model.config import ModelConfig

Activation = Literal["none", "silu", "tanh"]
LAYER_NORM_EPS = 1e-5


@dataclass(frozen=True)
class Param:
    """One tensor of the state dict: its key and shape (out, in) for matrices."""

    key: str
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        n = 1
        for s in self.shape:
            n *= s
        return n


@dataclass(frozen=True)
class Linear:
    """y = act(x @ W.T + b), W (n_out, n_in)."""

    name: str
    n_in: int
    n_out: int
    activation: Activation = "none"

    @property
    def weight(self) -> str:
        return f"{self.name}.weight"

    @property
    def bias(self) -> str:
        return f"{self.name}.bias"

    @property
    def params(self) -> tuple[Param, ...]:
        return Param(self.weight, (self.n_out, self.n_in)), Param(self.bias, (self.n_out,))


@dataclass(frozen=True)
class LayerNorm:
    """Normalise over the last axis (eps 1e-5), then scale and shift."""

    name: str
    dim: int
    eps: float = LAYER_NORM_EPS

    @property
    def weight(self) -> str:
        return f"{self.name}.weight"

    @property
    def bias(self) -> str:
        return f"{self.name}.bias"

    @property
    def params(self) -> tuple[Param, ...]:
        return Param(self.weight, (self.dim,)), Param(self.bias, (self.dim,))


@dataclass(frozen=True)
class ResBlock:
    """y = x + fc2(silu(fc1(norm(x)))) (without the ``x +`` when not ``residual``)."""

    name: str
    dim: int
    residual: bool

    @property
    def norm(self) -> LayerNorm:
        return LayerNorm(f"{self.name}.norm", self.dim)

    @property
    def fc1(self) -> Linear:
        return Linear(f"{self.name}.fc1", self.dim, self.dim, "silu")

    @property
    def fc2(self) -> Linear:
        return Linear(f"{self.name}.fc2", self.dim, self.dim)

    @property
    def params(self) -> tuple[Param, ...]:
        return (*self.norm.params, *self.fc1.params, *self.fc2.params)


@dataclass(frozen=True)
class GRUCell:
    """h' = (1 - z) n + z h with gates stacked (r, z, n) as torch's ``nn.GRU`` (one layer)."""

    name: str
    dim: int

    @property
    def weight_ih(self) -> str:
        return f"{self.name}.weight_ih_l0"

    @property
    def weight_hh(self) -> str:
        return f"{self.name}.weight_hh_l0"

    @property
    def bias_ih(self) -> str:
        return f"{self.name}.bias_ih_l0"

    @property
    def bias_hh(self) -> str:
        return f"{self.name}.bias_hh_l0"

    @property
    def params(self) -> tuple[Param, ...]:
        e3 = (3 * self.dim, self.dim)
        return (Param(self.weight_ih, e3), Param(self.weight_hh, e3),
                Param(self.bias_ih, (3 * self.dim,)), Param(self.bias_hh, (3 * self.dim,)))  # fmt: skip


@dataclass(frozen=True)
class GaussianHead:
    """Split (B, 2D) into mu and the raw log-variance, softly clamped to [logvar_min,
    logvar_max] as ``hi - softplus(hi - x)`` then ``lo + softplus(. - lo)``; log_var = 0 when the
    model is not ``probabilistic``. No parameters."""

    obs_dim: int
    logvar_min: float
    logvar_max: float
    probabilistic: bool
    params: tuple[Param, ...] = ()


Layer = Linear | LayerNorm | ResBlock | GRUCell | GaussianHead


@dataclass(frozen=True)
class Architecture:
    """The layers of one :class:`ModelConfig`, by role and in forward order."""

    cfg: ModelConfig

    @property
    def inp(self) -> Linear:
        return Linear("inp", self.cfg.input_dim, self.cfg.embed_dim)

    @property
    def enc(self) -> tuple[ResBlock, ...]:
        return self._blocks("enc")

    @property
    def bridge(self) -> GRUCell | Linear:
        """The temporal bridge: the GRU cell, or a per-step tanh layer when not ``recurrent``."""
        e = self.cfg.embed_dim
        return GRUCell("gru", e) if self.cfg.recurrent else Linear("bridge", e, e, "tanh")

    @property
    def to_latent(self) -> Linear:
        return Linear("to_latent", self.cfg.embed_dim, self.cfg.latent_dim, "silu")

    @property
    def from_latent(self) -> Linear:
        return Linear("from_latent", self.cfg.latent_dim, self.cfg.embed_dim)

    @property
    def dec(self) -> tuple[ResBlock, ...]:
        return self._blocks("dec")

    @property
    def out_norm(self) -> LayerNorm:
        return LayerNorm("out_norm", self.cfg.embed_dim)

    @property
    def head(self) -> Linear:
        return Linear("head", self.cfg.embed_dim, 2 * self.cfg.obs_dim)

    @property
    def gaussian(self) -> GaussianHead:
        c = self.cfg
        return GaussianHead(c.obs_dim, c.logvar_min, c.logvar_max, c.probabilistic)

    def _blocks(self, side: str) -> tuple[ResBlock, ...]:
        c = self.cfg
        return tuple(ResBlock(f"{side}.{i}", c.embed_dim, c.residual) for i in range(c.n_blocks))

    @cached_property
    def layers(self) -> tuple[Layer, ...]:
        """Every layer in the order one step applies them."""
        return (self.inp, *self.enc, self.bridge, self.to_latent, self.from_latent, *self.dec,
                self.out_norm, self.head, self.gaussian)  # fmt: skip

    @cached_property
    def params(self) -> tuple[Param, ...]:
        """The state dict's keys and shapes, in torch's order (the one table of key names)."""
        return tuple(p for layer in self.layers for p in layer.params)

    def parameter_count(self) -> int:
        return sum(p.size for p in self.params)

    def check(self, weights, where: str = "weights") -> None:
        """Raise :class:`CheckpointError` naming the first missing, extra or misshaped tensor."""
        expected = {p.key: p.shape for p in self.params}
        missing = [k for k in expected if k not in weights]
        extra = sorted(set(weights) - set(expected))
        if missing or extra:
            raise CheckpointError(
                f"{where}: tensors do not match the model config (missing {missing[:5]}, "
                f"unexpected {extra[:5]}); the weights belong to another model: re-save the "
                "checkpoint from the run that trained them"
            )
        for k, shape in expected.items():
            got = tuple(weights[k].shape)
            if got != shape:
                raise CheckpointError(
                    f"{where}: {k} has shape {got}, the model config needs {shape}; the weights "
                    "belong to another model"
                )


def architecture(cfg: ModelConfig) -> Architecture:
    """The architecture of ``cfg``."""
    return Architecture(cfg)
