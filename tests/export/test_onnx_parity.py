"""The exported ONNX model gives the torch model's and the numpy monitor's scores and verdicts.

Tolerance: per-dimension scores within 1e-3 absolute (float32, different summation orders).
"""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from rapt.export import export_onnx, read_contract
from rapt.model.network import RaptNet, gaussian_nll
from rapt.monitor import Monitor

TOL = 1e-3


@pytest.fixture(scope="module", params=["dynamics_ckpt", "recon_ckpt"])
def exported(request, tmp_path_factory):
    ckpt = request.getfixturevalue(request.param)
    path = export_onnx(ckpt, tmp_path_factory.mktemp("onnx") / "m.onnx")
    return ckpt, path


def test_export_is_self_contained_with_dynamic_batch_and_contract(exported):
    ckpt, path = exported
    model = onnx.load(str(path))
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in model.graph.initializer)
    assert model.graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"
    assert [o.name for o in model.graph.output] == ["mu", "log_var", "h_out"]
    c = read_contract(path)
    assert c["dim_names"] == ckpt.dim_names and c["objective"] == ckpt.model.objective
    assert c["rate_hz"] == pytest.approx(50.0) and c["calibration"] == ckpt.calibration.to_dict()


def test_streamed_rollouts_agree_across_torch_numpy_and_onnx(exported, test_set, tmp_path):
    """Over streamed faulted and nominal rollouts the three runtimes give the same scores and alarms."""
    ckpt, path = exported
    ck_dir = ckpt.save(tmp_path / "ck")
    net = RaptNet(ckpt.model).eval()
    net.load_state_dict({k: torch.from_numpy(v) for k, v in ckpt.weights.items()})
    dyn = ckpt.model.objective == "forward_dynamics"
    for i in (0, 44, 47):
        ep = test_set[i]
        z = ckpt.obs_norm(ep.obs)
        x = np.concatenate([z, ckpt.act_norm(ep.actions)], 1) if dyn else z
        with torch.no_grad():
            mu, lv, _ = net(torch.from_numpy(x)[None])
        if dyn:
            ref = gaussian_nll(torch.from_numpy(z[1:]), mu[0, :-1], lv[0, :-1]).numpy()
        else:
            ref = gaussian_nll(torch.from_numpy(z), mu[0], lv[0]).numpy()
        outs = {}
        for name, src in (("numpy", ck_dir), ("onnx", path)):
            m = Monitor.from_checkpoint(src)
            vs = [m.step(ep.obs[t], ep.actions[t]) for t in range(ep.length)]
            outs[name] = (np.stack([v.scores for v in vs]), np.array([v.is_anomaly for v in vs]),
                          np.array([v.risk for v in vs]))
        for name, (scores, _, _) in outs.items():
            got = scores[1:] if dyn else scores
            np.testing.assert_allclose(got, ref, atol=TOL, rtol=1e-4, err_msg=name)
        np.testing.assert_array_equal(outs["numpy"][1], outs["onnx"][1])
        np.testing.assert_allclose(outs["numpy"][2], outs["onnx"][2], atol=TOL, rtol=1e-4)
