"""The architecture spec is the one definition of the network that every backend reads."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import torch

from rapt.errors import CheckpointError
from rapt.model import ModelConfig, parameter_count
from rapt.model.network import RaptNet
from rapt.model.spec import Architecture

SRC = Path(__file__).resolve().parents[2] / "src" / "rapt"
CONFIGS = [
    dict(objective="reconstruction"),
    dict(objective="forward_dynamics", action_dim=3),
    dict(objective="reconstruction", recurrent=False),
    dict(objective="reconstruction", residual=False, n_blocks=0),
    dict(objective="forward_dynamics", action_dim=2, probabilistic=False, n_blocks=3),
]


@pytest.mark.parametrize("kw", CONFIGS, ids=["recon", "dynamics", "no-gru", "no-blocks", "squared"])
def test_torch_state_dict_is_the_spec_table(kw):
    """The torch module's state dict has exactly the spec's keys and shapes, in the spec's order."""
    cfg = ModelConfig(obs_dim=6, embed_dim=16, **kw)
    sd = RaptNet(cfg).state_dict()
    arch = Architecture(cfg)
    assert [(k, tuple(v.shape)) for k, v in sd.items()] == [(p.key, p.shape) for p in arch.params]
    assert parameter_count(cfg) == sum(v.numel() for v in sd.values())


def test_weights_that_do_not_match_the_config_are_named():
    """A missing or misshaped tensor is refused with its key and the shape the config needs."""
    cfg = ModelConfig(obs_dim=4, embed_dim=8, n_blocks=1)
    weights = {k: v.numpy() for k, v in RaptNet(cfg).state_dict().items()}
    arch = Architecture(cfg)
    arch.check(weights)
    with pytest.raises(CheckpointError, match="missing .*gru.weight_hh_l0"):
        arch.check({k: v for k, v in weights.items() if k != "gru.weight_hh_l0"})
    with pytest.raises(CheckpointError, match=r"head.weight has shape \(3, 8\)"):
        arch.check({**weights, "head.weight": np.zeros((3, 8), np.float32)})


def test_layers_are_in_forward_order_and_end_with_the_gaussian_head():
    """The layer list reads as the network: input, encoder, bridge, bottleneck, decoder, head."""
    arch = Architecture(ModelConfig(obs_dim=4, embed_dim=8, n_blocks=2))
    names = [getattr(layer, "name", type(layer).__name__) for layer in arch.layers]
    assert names == ["inp", "enc.0", "enc.1", "gru", "to_latent", "from_latent", "dec.0", "dec.1",
                     "out_norm", "head", "GaussianHead"]  # fmt: skip


def test_torch_forward_follows_the_spec_activations():
    """Torch's forward applies the spec's layers: the per-step bridge is tanh, the latent silu."""
    torch.manual_seed(0)
    cfg = ModelConfig(obs_dim=3, embed_dim=8, n_blocks=0, recurrent=False)
    net = RaptNet(cfg).eval()
    x = torch.randn(2, 5, 3)
    with torch.no_grad():
        y = torch.tanh(net.bridge(net.inp(x)))
        y = net.head(net.out_norm(net.from_latent(torch.nn.functional.silu(net.to_latent(y)))))
        mu, _, h = net(x)
    torch.testing.assert_close(mu, y[..., :3])
    assert torch.equal(h, torch.zeros(2, 8))


def _string_constants(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}


FUSED = sorted(str(p.relative_to(SRC)) for p in (SRC / "monitor" / "fused").glob("*.py"))


@pytest.mark.parametrize("module", ["model/network.py", "monitor/runtime.py", *FUSED,
                                    "monitor/torch_batch.py", "export/onnx_graph.py"])  # fmt: skip
def test_no_backend_spells_a_state_dict_key(module):
    """State-dict key names live in the spec's table only: no backend writes one as a string."""
    cfg = ModelConfig(obs_dim=4, action_dim=2, embed_dim=8, n_blocks=1)
    keys = {p.key for p in Architecture(cfg).params}
    keys |= {p.key for p in Architecture(ModelConfig(obs_dim=4, embed_dim=8, recurrent=False)).params}
    found = {s for s in _string_constants(SRC / module)
             if s in keys or s.endswith((".weight", ".bias", "_l0"))}  # fmt: skip
    assert not found, f"{module} spells state-dict keys {sorted(found)}; read them from rapt.model.spec"
