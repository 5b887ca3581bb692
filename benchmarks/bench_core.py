"""Core speed: streaming step latency, offline scoring and training throughput.

Run: ``python benchmarks/bench_core.py [--preset paper] [--steps 3000]``. Every figure has a
reference measured in the same run on the same weights and inputs, so ratios are comparable across
machines:

- streaming step: the torch-free monitor (``Monitor.step``, one thread) vs the same network stepped
  by torch eager (``RaptNet`` with T=1), by an onnxruntime session of the exported model (one
  thread), and the weight-streaming floor: the same chain of matrix-vector products over the same
  weights into preallocated buffers, timed alone.
- offline scoring: ``Scorer.score_episodes`` (numpy, batched over episodes) vs torch's fused
  sequence forward in ``no_grad``.
- training: window-steps per second of ``train_model``'s update (forward, backward, AdamW).
The shape is the G1 walking monitor: 96 observation and 29 action dimensions, forward dynamics.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread, as on a robot's control computer

import numpy as np  # noqa: E402
import torch  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from rapt.calibrate import Calibration, GateConfig, fit_calibration  # noqa: E402
from rapt.checkpoint import Checkpoint  # noqa: E402
from rapt.data.normalize import Normalizer  # noqa: E402
from rapt.model import parameter_count, preset  # noqa: E402
from rapt.model.network import RaptNet, gaussian_nll  # noqa: E402
from rapt.monitor import BatchMonitor, Monitor, Scorer  # noqa: E402

D, A = 96, 29


def _checkpoint(name: str) -> tuple[Checkpoint, RaptNet]:
    torch.manual_seed(0)
    cfg = preset(name, D, A, objective="forward_dynamics")
    net = RaptNet(cfg).eval()
    norm = Normalizer(np.zeros(D, np.float32), np.ones(D, np.float32))
    anorm = Normalizer(np.zeros(A, np.float32), np.ones(A, np.float32))
    ckpt = Checkpoint(cfg, {k: v.numpy() for k, v in net.state_dict().items()}, norm,
                      [f"d{i}" for i in range(D)], 0.02, anorm, [f"a{i}" for i in range(A)])
    rng = np.random.default_rng(0)
    traces = [(rng.normal(size=(100, D)), rng.normal(size=(100, D)), np.ones(100, bool))]
    cal = fit_calibration(traces, ckpt.dim_names, GateConfig())
    return ckpt.with_calibration(cal.to_dict()), net


def _percentiles(times: np.ndarray) -> tuple[float, float]:
    return float(np.median(times) * 1e3), float(np.percentile(times, 99) * 1e3)


def bench_stream(ckpt: Checkpoint, net: RaptNet, steps: int) -> dict[str, tuple[float, float]]:
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(steps, D)).astype(np.float32)
    act = rng.normal(size=(steps, A)).astype(np.float32)
    mon = Monitor(BatchMonitor(Scorer(ckpt), Calibration.from_dict(ckpt.calibration)))
    out = np.empty(steps)
    for t in range(steps):
        t0 = time.perf_counter()
        mon.step(obs[t], act[t])
        out[t] = time.perf_counter() - t0
    res = {"monitor": _percentiles(out[100:])}
    torch.set_num_threads(1)
    x = torch.from_numpy(np.concatenate([obs, act], 1))[:, None, None, :]
    h = None
    with torch.inference_mode():
        for t in range(steps):
            t0 = time.perf_counter()
            mu, lv, h = net(x[t], h)
            gaussian_nll(x[t, :, :, :D], mu, lv)
            out[t] = time.perf_counter() - t0
    res["torch eager"] = _percentiles(out[100:])
    res["onnxruntime session"] = _bench_ort(ckpt, obs, act, out)
    res["weight-streaming floor"] = _bench_floor(mon._batch.scorer.net, out)
    return res


def _bench_ort(ckpt: Checkpoint, obs: np.ndarray, act: np.ndarray, out: np.ndarray):
    """The exported graph, one thread, stepped with the same inputs by the caller."""
    import tempfile

    import onnxruntime as ort

    from rapt.export import export_onnx

    path = export_onnx(ckpt, Path(tempfile.mkdtemp()) / "m.onnx")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    h = np.zeros((1, ckpt.model.embed_dim), np.float32)
    for t in range(len(out)):
        t0 = time.perf_counter()
        _, _, h = sess.run(None, {"obs": obs[t : t + 1], "action": act[t : t + 1], "h_in": h})
        out[t] = time.perf_counter() - t0
    return _percentiles(out[100:])


def _bench_floor(net, out: np.ndarray):
    """Only the matrix-vector products of one step, over the same weights, into fixed buffers."""
    mats = [net.inp[0]] + [m for blk in net.enc for m in (blk[2][0], blk[3][0])]
    mats += [net.w_ih, net.w_hh, net.to_latent[0], net.from_latent[0]]
    mats += [m for blk in net.dec for m in (blk[2][0], blk[3][0])] + [net.head[0]]
    ins = [np.ones((1, m.shape[0]), np.float32) for m in mats]
    outs = [np.empty((1, m.shape[1]), np.float32) for m in mats]
    for t in range(len(out)):
        t0 = time.perf_counter()
        for x, m, o in zip(ins, mats, outs):
            np.matmul(x, m, out=o)
        out[t] = time.perf_counter() - t0
    return _percentiles(out[100:])


def bench_offline(ckpt: Checkpoint, net: RaptNet, episodes: int, length: int) -> dict[str, float]:
    from rapt.data import Episodes

    rng = np.random.default_rng(2)
    eps = Episodes(obs=[rng.normal(size=(length, D)) for _ in range(episodes)],
                   actions=[rng.normal(size=(length, A)) for _ in range(episodes)],
                   dim_names=ckpt.dim_names, action_names=ckpt.action_names)
    t0 = time.perf_counter()
    Scorer(ckpt).score_episodes(eps)
    numpy_rate = eps.n_steps / (time.perf_counter() - t0)
    x = torch.from_numpy(np.stack([np.concatenate([o, a], 1) for o, a in zip(eps.obs, eps.actions)]))
    t0 = time.perf_counter()
    with torch.inference_mode():
        net(x)
    return {"numpy scorer": numpy_rate, "torch sequence": eps.n_steps / (time.perf_counter() - t0)}


def bench_train(name: str, updates: int) -> float:
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    cfg = preset(name, D, A, objective="forward_dynamics")
    net = RaptNet(cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    x, y = torch.randn(32, 96, D + A), torch.randn(32, 96, D)
    t0 = time.perf_counter()
    for _ in range(updates):
        mu, lv, _ = net(x)
        loss = gaussian_nll(y, mu, lv).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return updates * x.shape[0] * x.shape[1] / (time.perf_counter() - t0)


def bench_batched(ckpt: Checkpoint, sizes: tuple[int, ...], steps: int = 20) -> list[tuple]:
    """Env-steps per second of the numpy and torch batch monitors, and the fraction of the
    machine's measured matrix-multiply rate (2 FLOPs per weight per env-step) that achieves."""
    from rapt.monitor.torch_batch import TorchBatchMonitor

    torch.set_num_threads(1)  # like numpy here (OMP_NUM_THREADS=1): rates per core
    a = np.random.default_rng(0).normal(size=(2048, 2048)).astype(np.float32)
    t0 = time.perf_counter()
    for _ in range(3):
        a @ a
    peak = 3 * 2 * 2048**3 / (time.perf_counter() - t0)
    flops = 2 * parameter_count(ckpt.model)
    cal = Calibration.from_dict(ckpt.calibration)
    rows = []
    for n in sizes:
        obs = np.random.default_rng(1).normal(size=(n, D)).astype(np.float32)
        act = np.random.default_rng(2).normal(size=(n, A)).astype(np.float32)
        for name, mon, o, u in (
            ("numpy", BatchMonitor(Scorer(ckpt), cal, n), obs, act),
            ("torch", TorchBatchMonitor(ckpt, n), torch.from_numpy(obs), torch.from_numpy(act)),
        ):
            k = max(3, steps if n < 1000 else 5)
            mon.step(o, u)
            t0 = time.perf_counter()
            for _ in range(k):
                mon.step(o, u)
            rate = n * k / (time.perf_counter() - t0)
            rows.append((name, n, rate, rate * flops / peak))
    return rows, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--steps", type=int, default=3000, help="streamed steps per row")
    ap.add_argument("--updates", type=int, default=5, help="training updates to time")
    args = ap.parse_args()
    ckpt, net = _checkpoint(args.preset)
    con = Console()
    con.print(f"preset [bold]{args.preset}[/] ({parameter_count(ckpt.model):,} parameters), "
              f"D={D}, A={A}, forward dynamics; {os.cpu_count()} CPUs")
    stream = bench_stream(ckpt, net, args.steps)
    t = Table(title="streaming step latency (one thread)")
    for c in ("runtime", "median ms", "p99 ms", "this / monitor", "this / floor"):
        t.add_column(c, justify="right")
    mon_med, floor = stream["monitor"][0], stream["weight-streaming floor"][0]
    for k, (med, p99) in stream.items():
        t.add_row(k, f"{med:.3f}", f"{p99:.3f}", f"{med / mon_med:.2f}x", f"{med / floor:.2f}x")
    con.print(t)
    off = bench_offline(ckpt, net, episodes=32, length=500)
    t = Table(title="offline scoring throughput (32 episodes x 500 steps)")
    t.add_column("scorer")
    t.add_column("steps/s", justify="right")
    t.add_column("ratio to torch", justify="right")
    for k, v in off.items():
        t.add_row(k, f"{v:,.0f}", f"{v / off['torch sequence']:.2f}x")
    con.print(t)
    rows, peak = bench_batched(ckpt, (1, 64, 4096))
    t = Table(title=f"batched monitoring, one thread (measured matrix-multiply rate "
                    f"{peak / 1e9:.1f} GFLOP/s)")
    for c in ("monitor", "envs", "env-steps/s", "fraction of matmul rate"):
        t.add_column(c, justify="right")
    for name, n, rate, frac in rows:
        t.add_row(name, str(n), f"{rate:,.0f}", f"{100 * frac:.1f}%")
    con.print(t)
    for name in dict.fromkeys([args.preset, "cpu"]):
        rate = bench_train(name, args.updates)
        con.print(f"training throughput, preset {name}: {rate:,.0f} window-steps/s "
                  f"(batch 32 x 96 steps, {torch.get_num_threads()} threads)")


if __name__ == "__main__":
    main()
