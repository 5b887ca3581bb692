"""The baselines share one torch training loop and define their networks once, at module level."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from rapt.baselines.training import freeze, train_updates  # noqa: E402

BASELINES = Path(__file__).resolve().parents[2] / "src" / "rapt" / "baselines"


def test_train_updates_steps_the_optimiser_and_records_each_loss():
    """Each update zeroes, back-propagates, clips, steps optimiser and scheduler; losses fall."""
    torch.manual_seed(0)
    net = torch.nn.Linear(3, 1)
    x, y = torch.randn(64, 3), torch.randn(64, 1)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=0.5)
    losses = train_updates(net, lambda: ((net(x) - y) ** 2).mean(), opt, 20, grad_clip=1.0,
                           scheduler=sched)  # fmt: skip
    assert len(losses) == 20 and losses[-1] < losses[0]
    assert opt.param_groups[0]["lr"] == pytest.approx(0.1 * 0.5**20)


def test_freeze_leaves_an_eval_module_without_gradients():
    """A frozen network is in eval mode and none of its parameters requires a gradient."""
    net = freeze(torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Dropout(0.5)))
    assert not net.training and not any(p.requires_grad for p in net.parameters())


@pytest.mark.parametrize("module", ["deepsvdd.py", "lstm_vae.py", "patchad.py"])
def test_no_detector_writes_its_own_training_loop_or_nested_modules(module):
    """The detectors call train_updates (no backward() of their own) and define no class in a function."""
    tree = ast.parse((BASELINES / module).read_text())
    calls = {n.func.attr for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)}
    assert not calls & {"backward", "zero_grad", "clip_grad_norm_"}, module
    for fn in (n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))):
        assert not any(isinstance(c, ast.ClassDef) for c in ast.walk(fn)), f"{module}: class inside {fn.name}"
