"""Fit the network to nominal episodes by Gaussian negative log-likelihood."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from rapt._threads import apply_threads, choose_threads
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.data.normalize import Normalizer
from rapt.errors import ConfigError, DataError
from rapt.model.config import ModelConfig, parameter_count
from rapt.model.network import RaptNet, gaussian_nll
from rapt.train.config import TrainConfig
from rapt.train.report import fit_report, learning_report
from rapt.train.state import load_state, save_state
from rapt.train.windows import WindowSampler


def resolve_device(name: str) -> torch.device:
    """The training device for ``TrainConfig.device``."""
    from rapt.errors import ConfigError

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError:
        raise ConfigError(f"device={name!r}; use auto, cpu, cuda or cuda:N") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} but torch sees no CUDA GPU; use device='auto' or 'cpu'")
    if dev.type not in ("cpu", "cuda"):
        raise ConfigError(f"device={name!r}; use auto, cpu, cuda or cuda:N")
    return dev


def _normalised(eps: Episodes, obs_norm: Normalizer, act_norm: Normalizer | None):
    z = [obs_norm(o) for o in eps.obs]
    za = [act_norm(a) for a in eps.actions] if act_norm is not None and eps.actions else None
    return z, za


def _padded(sampler: WindowSampler) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    t_max, b = int(sampler.lengths.max()), len(sampler.inputs)
    x = np.zeros((b, t_max, sampler.inputs[0].shape[1]), np.float32)
    y = np.zeros((b, t_max, sampler.targets[0].shape[1]), np.float32)
    m = np.zeros((b, t_max), np.float32)
    for i, (xi, yi) in enumerate(zip(sampler.inputs, sampler.targets)):
        x[i, : len(xi)], y[i, : len(yi)], m[i, : len(xi)] = xi, yi, 1.0
    return torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(m)


@torch.no_grad()
def evaluate_nll_per_dim(net: RaptNet, data: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
                         chunk: int = 64) -> np.ndarray:  # fmt: skip
    """Mean NLL of each dimension (D,) over whole episodes run from a zero state (as deployed)."""
    net.eval()
    dev = next(net.parameters()).device
    x, y, m = data
    total, count = None, 0.0
    for s in range(0, x.shape[0], chunk):
        xs, ys, ms = (a[s : s + chunk].to(dev) for a in (x, y, m))
        mu, lv, _ = net(xs)
        part = (gaussian_nll(ys, mu, lv) * ms[..., None]).sum((0, 1)).double().cpu().numpy()
        total = part if total is None else total + part
        count += float(ms.sum())
    net.train()
    return total / max(count, 1.0)


def evaluate_nll(net: RaptNet, data: tuple[torch.Tensor, torch.Tensor, torch.Tensor], chunk: int = 64) -> float:
    """Mean per-dimension NLL over whole episodes run from a zero state (as deployed)."""
    return float(evaluate_nll_per_dim(net, data, chunk).mean())


FIT_EPISODES = 64
"""Training episodes (an evenly spaced subset of longer sets) on which the training NLL is taken."""


def _fit_subset(eps: Episodes) -> Episodes:
    if len(eps) <= FIT_EPISODES:
        return eps
    return eps.select(np.linspace(0, len(eps) - 1, FIT_EPISODES).round().astype(int))


def _with_indicator(data: tuple[torch.Tensor, torch.Tensor, torch.Tensor], model_cfg: ModelConfig):
    """Evaluation inputs of a ``channel_mask`` model: nothing missing, the indicator zero."""
    if not model_cfg.channel_mask:
        return data
    x, y, m = data
    return torch.cat([x, x.new_zeros(*x.shape[:2], model_cfg.obs_dim)], dim=-1), y, m


def _drop_inputs(x: torch.Tensor, p: float) -> torch.Tensor:
    keep = (torch.rand_like(x) >= p).to(x.dtype)
    return x * keep / (1.0 - p)


def train_model(
    train: Episodes,
    val: Episodes,
    model_cfg: ModelConfig,
    cfg: TrainConfig | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    init: Checkpoint | None = None,
) -> Checkpoint:
    """Train on ``train``, early-stop on ``val``; returns an uncalibrated checkpoint of the best model.

    With ``out_dir`` the training state is saved at every validation pass, and ``resume=True``
    continues from it (same result as an uninterrupted run, up to floating-point reordering).
    ``init`` fine-tunes a trained checkpoint instead: its weights are the start and its
    normalisation is kept (``model_cfg`` must be its model), so scores stay on its scale; its
    weights come back unchanged unless validation NLL improves on theirs.
    """
    cfg = cfg or TrainConfig()
    if init is not None and (init.model != model_cfg or list(init.dim_names) != list(train.dim_names)):
        raise ConfigError(f"{train.source}: fine-tuning needs the checkpoint's own model and "
                          f"channels ({len(init.dim_names)} channels); pass its model config")
    train.check_finite()
    val.check_finite()
    dynamics = model_cfg.objective == "forward_dynamics"
    if dynamics and (train.actions is None or val.actions is None):
        raise DataError(f"{train.source}: forward dynamics needs actions in the training data")
    torch.manual_seed(cfg.seed)
    n_params = parameter_count(model_cfg)
    threads = choose_threads(cfg.threads, n_params)
    apply_threads(threads.n)
    rng = np.random.default_rng(cfg.seed)
    if init is not None:
        obs_norm, act_norm = init.obs_norm, init.act_norm
    else:
        obs_norm = Normalizer.fit(train.obs)
        act_norm = Normalizer.fit(train.actions) if train.actions is not None else None
    z, za = _normalised(train, obs_norm, act_norm)
    sampler = WindowSampler(z, za, dynamics, cfg.window, cfg.burn_in, cfg.start_fraction)
    vz, vza = _normalised(val, obs_norm, act_norm)
    val_data = _with_indicator(_padded(WindowSampler(vz, vza, dynamics, cfg.window, cfg.burn_in,
                                                     0.0)), model_cfg)  # fmt: skip
    masker = None
    if model_cfg.channel_mask:
        from rapt.train.masking import ChannelMasker, mask_groups

        masker = ChannelMasker(mask_groups(list(train.dim_names), train.channels),
                               model_cfg.obs_dim, cfg.mask_prob)  # fmt: skip

    device = resolve_device(cfg.device)
    amp = cfg.amp and device.type == "cuda"
    net = RaptNet(model_cfg).to(device)
    if init is not None:
        net.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in init.weights.items()})
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    best = {k: v.detach().clone() for k, v in net.state_dict().items()}
    info = {"update": 0, "best_val": math.inf, "bad_evals": 0, "history": []}
    out = Path(out_dir) if out_dir is not None else None
    if init is not None:  # fine-tuning keeps the checkpoint unless validation improves on it
        info["best_val"] = evaluate_nll(net, val_data)
    if resume and out is not None:
        loaded = load_state(out, net, opt, rng)
        if loaded is not None:
            best, info = loaded

    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("[bold]train"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TextColumn("{task.fields[losses]}"), TimeRemainingColumn(), disable=not progress)
    running, t0 = None, time.time()
    with bar:
        task = bar.add_task("train", total=cfg.max_updates, completed=info["update"], losses="")
        while info["update"] < cfg.max_updates and info["bad_evals"] < cfg.patience:
            x, y, m = (torch.from_numpy(a).to(device) for a in sampler.sample(rng, cfg.batch_size))
            if cfg.input_noise > 0:
                x = x + cfg.input_noise * torch.randn_like(x)
            if cfg.input_dropout > 0:
                x = _drop_inputs(x, cfg.input_dropout)
            if masker is not None:  # hidden channels drift from the truth, the indicator says which
                ind = torch.from_numpy(masker.sample(rng, x.shape[0], x.shape[1])).to(device)
                d = model_cfg.obs_dim
                drift = torch.cumsum(torch.randn_like(ind) * (cfg.mask_drift * ind), dim=1)
                x = torch.cat([x[..., :d] + drift, x[..., d:], ind], dim=-1)
            with torch.autocast("cuda", dtype=torch.bfloat16, enabled=amp):
                mu, lv, _ = net(x)
            nll = gaussian_nll(y, mu.float(), lv.float()).mean(-1)
            loss = (nll * m).sum() / m.sum().clamp_min(1.0)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            opt.step()
            info["update"] += 1
            lv_ = float(loss.detach())
            running = lv_ if running is None else 0.95 * running + 0.05 * lv_
            if info["update"] % cfg.eval_every == 0 or info["update"] == cfg.max_updates:
                v = evaluate_nll(net, val_data)
                improved = v < info["best_val"] - 1e-4
                if improved:
                    info["best_val"], info["bad_evals"] = v, 0
                    best = {k: t.detach().clone() for k, t in net.state_dict().items()}
                else:
                    info["bad_evals"] += 1
                info["history"].append({"update": info["update"], "train_nll": running,
                                        "val_nll": v, "seconds": time.time() - t0})
                if out is not None:
                    save_state(out, net, opt, best, info, rng)
            last = info["history"][-1]["val_nll"] if info["history"] else float("nan")
            bar.update(task, completed=info["update"],
                       losses=f"train {running:.3f}  val {last:.3f}  best {info['best_val']:.3f}")
    # the training NLL as the validation NLL is taken: best weights, whole episodes, zero state
    net.load_state_dict(best)
    fz, fza = _normalised(_fit_subset(train), obs_norm, act_norm)
    train_dims = evaluate_nll_per_dim(net, _with_indicator(_padded(WindowSampler(
        fz, fza, dynamics, cfg.window, cfg.burn_in, 0.0)), model_cfg))  # fmt: skip
    val_dims = evaluate_nll_per_dim(net, val_data)
    fit = fit_report(float(train_dims.mean()), float(val_dims.mean()), int(sampler.lengths.sum()),
                     train.dt, n_params, int(sampler.lengths.sum()) * train.obs_dim,
                     dims=(list(train.dim_names), train_dims, val_dims))
    stopped_early = info["bad_evals"] >= cfg.patience
    learning = learning_report(info["history"], cfg.max_updates, stopped_early)
    if learning is not None:
        fit["learning"] = learning
    weights = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in best.items()}
    return Checkpoint(
        model=model_cfg,
        weights=weights,
        obs_norm=obs_norm,
        act_norm=act_norm,
        dim_names=list(train.dim_names),
        action_names=train.action_names,
        dt=train.dt,
        history=info["history"],
        train_config={**cfg.to_dict(), "device_used": str(device), "stopped_early": stopped_early,
                      "updates": info["update"], "best_val_nll": info["best_val"],
                      "threads_used": threads.n, "threads_reason": threads.reason, "fit": fit},
        channels=train.channels,
    )
