"""Build the monitor network as an ONNX graph straight from the checkpoint's weights.

The graph is stateless and the runtime owns the state::

    obs (B, D) [, action (B, A)], h_in (B, E)  ->  mu (B, D), log_var (B, D), h_out (B, E)

Normalisation is inside the graph, and ``mu`` / ``log_var`` describe the observation in physical
units (reconstruction: o_t; forward dynamics: o_{t+1}). The batch axis is dynamic. The contract
(dimension names, rate, objective, normalisation, calibration, schema version) is stored as JSON
in the model's metadata. Weights are embedded: there is no external data file.

Building the graph from the weights (rather than tracing torch) keeps export torch-free; the graph
walks the same architecture spec (:mod:`rapt.model.spec`) as :class:`rapt.monitor.runtime.NumpyNet`,
op for op.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from rapt._atomic import atomic_path
from rapt._deps import require
from rapt.checkpoint import SCHEMA_VERSION, Checkpoint
from rapt.model import spec
from rapt.model.gaussian import soft_clamp
from rapt.model.spec import Architecture

OPSET = 17
CONTRACT_KEY = "rapt_contract"


class _Graph:
    def __init__(self, helper, numpy_helper) -> None:
        self.h, self.nh = helper, numpy_helper
        self.nodes: list = []
        self.inits: list = []
        self._n = 0

    def name(self, base: str) -> str:
        self._n += 1
        return f"{base}_{self._n}"

    def const(self, arr: np.ndarray, base: str) -> str:
        n = self.name(base)
        self.inits.append(self.nh.from_array(np.ascontiguousarray(arr), n))
        return n

    def op(self, kind: str, inputs: list[str], base: str | None = None, out: str | None = None, **attrs) -> str:
        o = out or self.name(base or kind.lower())
        self.nodes.append(self.h.make_node(kind, inputs, [o], **attrs))
        return o

    def linear(self, x: str, w: np.ndarray, b: np.ndarray, base: str) -> str:
        y = self.op("MatMul", [x, self.const(w.T.astype(np.float32), base + ".wT")])
        return self.op("Add", [y, self.const(b.astype(np.float32), base + ".b")])

    def silu(self, x: str) -> str:
        return self.op("Mul", [x, self.op("Sigmoid", [x])])

    def layer_norm(self, x: str, w: np.ndarray, b: np.ndarray, base: str, eps: float) -> str:
        return self.op("LayerNormalization", [x, self.const(w, base + ".w"), self.const(b, base + ".b")],
                       axis=-1, epsilon=eps)

    def cols(self, x: str, lo: int, hi: int) -> str:
        starts = self.const(np.array([lo], np.int64), "lo")
        ends = self.const(np.array([hi], np.int64), "hi")
        axes = self.const(np.array([1], np.int64), "axis")
        return self.op("Slice", [x, starts, ends, axes])


def _network(g: _Graph, ckpt: Checkpoint, x: str, h_in: str) -> tuple[str, str, str]:
    """The step's nodes, one architecture layer at a time (:mod:`rapt.model.spec`)."""
    w = ckpt.weights
    arch = Architecture(ckpt.model)
    y, h_out = x, h_in
    *layers, head = arch.layers
    for layer in layers:
        if isinstance(layer, spec.GRUCell):
            y = h_out = _gru(g, w, layer, y, h_in)
        else:
            y = _layer(g, w, layer, y)
            if layer == arch.bridge:  # a per-step bridge: the state passes through
                h_out = g.op("Identity", [h_in], out="h_out")
    mu_n, lv = _gaussian(g, head, y)
    return mu_n, lv, h_out


def _layer(g: _Graph, w, layer: spec.Layer, y: str) -> str:
    if isinstance(layer, spec.Linear):
        y = g.linear(y, w[layer.weight], w[layer.bias], layer.name)
        return {"none": lambda v: v, "silu": g.silu, "tanh": lambda v: g.op("Tanh", [v])}[layer.activation](y)
    if isinstance(layer, spec.LayerNorm):
        return g.layer_norm(y, w[layer.weight], w[layer.bias], layer.name, layer.eps)
    if isinstance(layer, spec.ResBlock):
        z = _layer(g, w, layer.fc2, _layer(g, w, layer.fc1, _layer(g, w, layer.norm, y)))
        return g.op("Add", [y, z]) if layer.residual else z
    raise TypeError(f"no ONNX nodes for layer {layer!r}")


def _gru(g: _Graph, w, cell: spec.GRUCell, y: str, h_in: str) -> str:
    e = cell.dim
    gi = g.linear(y, w[cell.weight_ih], w[cell.bias_ih], "gru.ih")
    gh = g.linear(h_in, w[cell.weight_hh], w[cell.bias_hh], "gru.hh")
    r = g.op("Sigmoid", [g.op("Add", [g.cols(gi, 0, e), g.cols(gh, 0, e)])])
    zg = g.op("Sigmoid", [g.op("Add", [g.cols(gi, e, 2 * e), g.cols(gh, e, 2 * e)])])
    n = g.op("Tanh", [g.op("Add", [g.cols(gi, 2 * e, 3 * e), g.op("Mul", [r, g.cols(gh, 2 * e, 3 * e)])])])
    # h' = n + z * (h - n)  ==  (1 - z) * n + z * h
    return g.op("Add", [n, g.op("Mul", [zg, g.op("Sub", [h_in, n])])], out="h_out")


class _Value:
    """A graph value that the shared head arithmetic (:mod:`rapt.model.gaussian`) runs on:
    ``a + b``, ``a - b`` and ``np.logaddexp(0, a)`` (softplus) each add one node."""

    def __init__(self, g: _Graph, name: str) -> None:
        self.g, self.name = g, name

    def _node(self, kind: str, *args: _Value) -> _Value:
        if not all(isinstance(a, _Value) for a in args):
            raise TypeError(f"ONNX tracing: {kind} of {args!r}; make constants graph values first")
        return _Value(self.g, self.g.op(kind, [a.name for a in args]))

    def __add__(self, other: _Value) -> _Value:
        return self._node("Add", self, other)

    def __sub__(self, other: _Value) -> _Value:
        return self._node("Sub", self, other)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if ufunc is np.logaddexp and method == "__call__" and not kwargs and inputs[0] == 0:
            return self._node("Softplus", inputs[1])
        return NotImplemented


def _gaussian(g: _Graph, head: spec.GaussianHead, out: str) -> tuple[str, str]:
    d = head.obs_dim
    mu_n, raw = g.cols(out, 0, d), g.cols(out, d, 2 * d)
    hi = _Value(g, g.const(np.array(head.logvar_max, np.float32), "lv_max"))
    lo = _Value(g, g.const(np.array(head.logvar_min, np.float32), "lv_min"))
    lv = soft_clamp(_Value(g, raw), lo, hi).name
    if not head.probabilistic:  # unit variance: log_var = 0, same shape as mu
        lv = g.op("Mul", [mu_n, g.const(np.array(0.0, np.float32), "zero")])
    return mu_n, lv


def export_onnx(ckpt: Checkpoint, path: str | os.PathLike) -> Path:
    """Write ``ckpt`` as a self-contained ONNX model at ``path`` (atomic). A channel-mask model is
    exported as its scoring view (:meth:`Checkpoint.scoring_view`): the graph scores, and takes
    no mask."""
    onnx = require("onnx", extra="dev", purpose="ONNX export")
    from onnx import TensorProto, helper, numpy_helper

    ckpt = ckpt.scoring_view()
    cfg = ckpt.model
    g = _Graph(helper, numpy_helper)
    mean, std = ckpt.obs_norm.mean.astype(np.float32), ckpt.obs_norm.std.astype(np.float32)
    z = g.op("Div", [g.op("Sub", ["obs", g.const(mean, "obs_mean")]), g.const(std, "obs_std")])
    inputs = [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", cfg.obs_dim])]
    if cfg.objective == "forward_dynamics":
        am, asd = ckpt.act_norm.mean.astype(np.float32), ckpt.act_norm.std.astype(np.float32)
        za = g.op("Div", [g.op("Sub", ["action", g.const(am, "act_mean")]), g.const(asd, "act_std")])
        z = g.op("Concat", [z, za], axis=1)
        inputs.append(helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", cfg.action_dim]))
    inputs.append(helper.make_tensor_value_info("h_in", TensorProto.FLOAT, ["batch", cfg.embed_dim]))
    mu_n, lv_n, _ = _network(g, ckpt, z, "h_in")
    # physical units: mu = mu_n * std + mean, log_var = lv_n + 2 log std
    g.op("Add", [g.op("Mul", [mu_n, g.const(std, "std")]), g.const(mean, "mean")], out="mu")
    g.op("Add", [lv_n, g.const(2 * np.log(std).astype(np.float32), "two_log_std")], out="log_var")
    outputs = [
        helper.make_tensor_value_info("mu", TensorProto.FLOAT, ["batch", cfg.obs_dim]),
        helper.make_tensor_value_info("log_var", TensorProto.FLOAT, ["batch", cfg.obs_dim]),
        helper.make_tensor_value_info("h_out", TensorProto.FLOAT, ["batch", cfg.embed_dim]),
    ]
    graph = helper.make_graph(g.nodes, "rapt_monitor", inputs, outputs, g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="rapt-monitor")
    model.ir_version = 8
    helper.set_model_props(model, {CONTRACT_KEY: json.dumps(contract(ckpt))})
    onnx.checker.check_model(model)
    path = Path(path)
    with atomic_path(path) as tmp:
        onnx.save_model(model, str(tmp), save_as_external_data=False)
    return path


def contract(ckpt: Checkpoint) -> dict[str, Any]:
    """What a runtime needs besides the graph."""
    return {
        "schema_version": SCHEMA_VERSION,
        "model": ckpt.model.to_dict(),
        "dim_names": ckpt.dim_names,
        "action_names": ckpt.action_names,
        "dt": ckpt.dt,
        "rate_hz": 1.0 / ckpt.dt,
        "objective": ckpt.model.objective,
        "obs_mean": ckpt.obs_norm.mean.tolist(),
        "obs_std": ckpt.obs_norm.std.tolist(),
        "act_mean": None if ckpt.act_norm is None else ckpt.act_norm.mean.tolist(),
        "act_std": None if ckpt.act_norm is None else ckpt.act_norm.std.tolist(),
        "calibration": None if ckpt.calibration is None else ckpt.calibration.to_dict(),
        "outputs": "mu, log_var in physical units; h_out is the next recurrent state",
    }


def read_contract(path: str | os.PathLike) -> dict[str, Any]:
    """The contract stored in an exported model's metadata (onnxruntime only)."""
    import onnxruntime as ort

    from rapt.errors import CheckpointError

    try:
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:
        raise CheckpointError(f"{path}: not a loadable ONNX model ({exc})") from exc
    meta = sess.get_modelmeta().custom_metadata_map
    if CONTRACT_KEY not in meta:
        raise CheckpointError(f"{path}: no '{CONTRACT_KEY}' metadata; export it with 'rapt export'")
    c = json.loads(meta[CONTRACT_KEY])
    if c.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(f"{path}: contract schema {c.get('schema_version')} is not {SCHEMA_VERSION}")
    return c
