"""The one torch training loop the baselines share.

Each baseline draws its own batches and defines its own loss; this module owns the rest of an
update (zero_grad, backward, optional gradient clipping, optimiser and scheduler step), the loss
history, and freezing the fitted network for scoring (eval mode, no gradients). Imported only from
inside ``fit``, so importing :mod:`rapt.baselines` does not load torch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn


def train_updates(
    net: nn.Module,
    batch_loss: Callable[[], torch.Tensor],
    optimizer: torch.optim.Optimizer,
    updates: int,
    grad_clip: float | None = None,
    scheduler: Any = None,
) -> list[float]:
    """Run ``updates`` optimiser steps on ``batch_loss()`` (it draws its own batch); return the
    training loss of each update. ``grad_clip``: max gradient norm (None: no clipping)."""
    losses = []
    for _ in range(updates):
        loss = batch_loss()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
        optimizer.step()
        if scheduler is not None:
            scheduler.step()
        losses.append(loss.item())
    return losses


def freeze(net: nn.Module) -> nn.Module:
    """``net`` in eval mode with every parameter's gradient off (what scoring and streams use)."""
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net
