"""Core speed: streaming step latency, offline scoring and training throughput.

Run: ``python benchmarks/bench_core.py [--preset paper] [--steps 3000] [--only stream]``. Every
figure has a reference measured in the same run on the same weights and inputs, so ratios are
comparable across machines:

- streaming step: the torch-free monitor (``Monitor.step``, one thread, the staleness guard on as
  by default) with its fused numba kernel
  and with the numpy reference backend, vs the same network stepped by torch eager (``RaptNet``
  with T=1), by an onnxruntime session of the exported model (one thread), and two
  weight-streaming floors: the same chain of matrix-vector products over the same weights into
  preallocated buffers, timed alone, by numpy (``np.matmul``) and by the fused kernel's own
  matrix-vector loops (numba, no nonlinearities). Ratios use the lower floor. A last row, not a
  floor, only reads the packed weights once (a vectorised sum): the memory bound. The variants run
  interleaved in rounds (``--rounds``) so that load from other processes hits all of them alike;
  the targets of the latency issue are checked in the same run: median at least 1.5x below
  onnxruntime, p99 under 0.4 ms, within 1.3x of the floor.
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
from rapt.data import Episodes  # noqa: E402
from rapt.data.normalize import Normalizer  # noqa: E402
from rapt.model import parameter_count, preset  # noqa: E402
from rapt.model.network import RaptNet, gaussian_nll  # noqa: E402
from rapt.monitor import BatchMonitor, Monitor, Scorer  # noqa: E402
from rapt.monitor.staleness import StalenessGuard  # noqa: E402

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
    # the staleness guard every calibration fits, so the streamed rows time the default monitor
    nominal = Episodes([traces[0][1].astype(np.float32)], ckpt.dim_names, dt=0.02)
    cal.staleness = StalenessGuard().fit(nominal).to_dict()
    return ckpt.with_calibration(cal.to_dict()), net


def _percentiles(times: np.ndarray) -> tuple[float, float]:
    return float(np.median(times) * 1e3), float(np.percentile(times, 99) * 1e3)


def bench_stream(
    ckpt: Checkpoint, net: RaptNet, steps: int, rounds: int = 10
) -> dict[str, tuple[float, float]]:
    """Median and p99 (ms) of one streamed step per runtime, the runtimes interleaved in rounds."""
    rng = np.random.default_rng(1)
    warm = 100
    obs = rng.normal(size=(warm + steps, D)).astype(np.float32)
    act = rng.normal(size=(warm + steps, A)).astype(np.float32)
    cal = Calibration.from_dict(ckpt.calibration)
    mon_np = Monitor(BatchMonitor(Scorer(ckpt), cal), backend="numpy")
    runners = {}
    try:
        mon_fused = Monitor(BatchMonitor(Scorer(ckpt), cal), backend="fused")
        runners["monitor (fused)"] = lambda t: mon_fused.step(obs[t], act[t])
    except Exception as exc:  # numba missing: the numpy rows still run
        print(f"fused monitor unavailable: {exc}")
        mon_fused = None
    runners["monitor (numpy)"] = lambda t: mon_np.step(obs[t], act[t])
    runners["torch eager"] = _torch_stepper(net, obs, act)
    runners["onnxruntime session"] = _ort_stepper(ckpt, obs, act)
    runners["numpy floor"] = _numpy_floor(mon_np._batch.scorer.net)
    if mon_fused is not None:
        runners["fused floor"] = _fused_floor(mon_fused._fused)
        runners["weight read (bound)"] = _read_bound(mon_fused._fused)
    times = {k: np.empty(steps) for k in runners}
    for run in runners.values():
        for t in range(warm):
            run(t)
    clock = time.perf_counter
    bounds = np.linspace(0, steps, rounds + 1).astype(int)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        for k, run in runners.items():
            out = times[k]
            for i in range(lo, hi):
                t0 = clock()
                run(warm + i)
                out[i] = clock() - t0
    return {k: _percentiles(v) for k, v in times.items()}


def _torch_stepper(net: RaptNet, obs: np.ndarray, act: np.ndarray):
    torch.set_num_threads(1)
    x = torch.from_numpy(np.concatenate([obs, act], 1))[:, None, None, :]
    state = [None]

    def run(t: int) -> None:
        with torch.inference_mode():
            mu, lv, state[0] = net(x[t], state[0])
            gaussian_nll(x[t, :, :, :D], mu, lv)

    return run


def _ort_stepper(ckpt: Checkpoint, obs: np.ndarray, act: np.ndarray):
    """The exported graph, one thread, stepped with the same inputs by the caller."""
    import tempfile

    import onnxruntime as ort

    from rapt.export import export_onnx

    path = export_onnx(ckpt, Path(tempfile.mkdtemp()) / "m.onnx")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    state = [np.zeros((1, ckpt.model.embed_dim), np.float32)]

    def run(t: int) -> None:
        _, _, state[0] = sess.run(None, {"obs": obs[t : t + 1], "action": act[t : t + 1],
                                         "h_in": state[0]})  # fmt: skip

    return run


def _numpy_floor(net):
    """Only the matrix-vector products of one step, over the same weights, into fixed buffers."""
    mats = net.matrices  # (in, out), in the order the step multiplies them
    ins = [np.ones((1, m.shape[0]), np.float32) for m in mats]
    outs = [np.empty((1, m.shape[1]), np.float32) for m in mats]
    work = list(zip(ins, mats, outs))

    def run(t: int) -> None:
        for x, m, o in work:
            np.matmul(x, m, out=o)

    return run


def _fused_floor(fused):
    """The same products with the fused kernel's own loops (numba) over its packed weights: the
    matrices (out, in) in reading order in one aligned buffer, nothing but the products (and a
    zero bias: the kernel has one loop for both)."""
    from numba import njit

    from rapt.monitor.fused.kernels import linear

    @njit(nogil=True)  # a closure: compiled per run (about a second), not cached
    def chain(ws, x, b, y):
        for w in ws:
            linear(w, x[: w.shape[1]], b[: w.shape[0]], y[: w.shape[0]])

    ws = tuple(fused.matrices)
    width = max(max(w.shape) for w in ws)
    x, b, y = np.ones(width, np.float32), np.zeros(width, np.float32), np.empty(width, np.float32)
    chain(ws, x, b, y)
    return lambda t: chain(ws, x, b, y)


def _read_bound(fused):
    """Not a floor of the step: one vectorised pass summing the packed weights, no products. The
    time one core needs just to read the weights from wherever they live between steps (here the
    L3: 6.5 MB does not fit a 2 MB L2), which no float32 implementation can beat."""
    from numba import njit

    @njit(nogil=True, fastmath={"reassoc", "contract"}, boundscheck=False)
    def read(w):
        acc = np.float32(0.0)
        for i in range(w.shape[0]):
            acc += w[i]
        return acc

    read(fused.wf)
    return lambda t: read(fused.wf)


TARGETS = (
    ("median: onnxruntime / monitor (fused)", ">= 1.5"),
    ("p99 of monitor (fused)", "< 0.4 ms"),
    ("median: monitor (fused) / lower floor", "<= 1.3"),
)


def stream_targets(stream: dict[str, tuple[float, float]]) -> list[tuple[str, str, str, bool]]:
    """The latency issue's three targets, from one run's table: (what, value, target, passed)."""
    if "monitor (fused)" not in stream:
        return [(name, "n/a", goal, False) for name, goal in TARGETS]
    med, p99 = stream["monitor (fused)"]
    floor = min(stream[k][0] for k in ("numpy floor", "fused floor") if k in stream)
    speedup = stream["onnxruntime session"][0] / med
    values = ((f"{speedup:.2f}x", speedup >= 1.5), (f"{p99:.3f} ms", p99 < 0.4),
              (f"{med / floor:.2f}x", med / floor <= 1.3))  # fmt: skip
    return [(name, v, goal, ok) for (name, goal), (v, ok) in zip(TARGETS, values)]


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
    ap.add_argument("--rounds", type=int, default=10, help="interleaved rounds of the stream rows")
    ap.add_argument("--updates", type=int, default=5, help="training updates to time")
    ap.add_argument(
        "--only",
        choices=("all", "stream"),
        default="all",
        help="stream: only the streaming step latency table and its targets",
    )
    args = ap.parse_args()
    ckpt, net = _checkpoint(args.preset)
    con = Console()
    con.print(f"preset [bold]{args.preset}[/] ({parameter_count(ckpt.model):,} parameters), "
              f"D={D}, A={A}, forward dynamics; {os.cpu_count()} CPUs")
    stream = bench_stream(ckpt, net, args.steps, args.rounds)
    t = Table(title=f"streaming step latency (one thread, {args.steps} steps, {args.rounds} rounds)")
    for c in ("runtime", "median ms", "p99 ms", "this / monitor (fused)", "this / floor"):
        t.add_column(c, justify="right")
    ref = stream.get("monitor (fused)", stream["monitor (numpy)"])[0]
    floor = min(stream[k][0] for k in ("numpy floor", "fused floor") if k in stream)
    for k, (med, p99) in stream.items():
        t.add_row(k, f"{med:.3f}", f"{p99:.3f}", f"{med / ref:.2f}x", f"{med / floor:.2f}x")
    con.print(t)
    t = Table(title="latency targets (same run; floor: the lower of the two floors)")
    for c in ("target", "measured", "goal", "result"):
        t.add_column(c, justify="right")
    for name, value, goal, ok in stream_targets(stream):
        t.add_row(name, value, goal, "[green]PASS[/]" if ok else "[red]FAIL[/]")
    con.print(t)
    if args.only == "stream":
        return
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
