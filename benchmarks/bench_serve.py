"""rapt serve over loopback DDS: latency, message loss, CPU use and verdict equality.

Run: ``python benchmarks/bench_serve.py CHECKPOINT EPISODES [--rates 50,500] [--seconds 60]``

For each state rate, starts ``rapt serve CHECKPOINT --dds --interface lo`` as its own process and
plays G1 episodes (simulator layout, e.g. from ``rapt sim collect``) on the bus as a robot would
(rt/cmd_vel, rt/lowstate, rt/lowcmd; at 500 Hz each 50 Hz step is sent 10 times, each with its
command), with 0.2 s of silence between episodes, so that the served monitor's watchdog resets it
at each episode, as offline scoring does. Reported per rate:

- latency: the wall time from writing a state to receiving its verdict in this process
  (median, p99, p99.9, max), over all scored ticks;
- loss: states published vs received by rapt serve (its own counter), ticks expected vs scored;
- watchdog: from an episode's last state to the first stale verdict (limit 1.5 periods, 30 ms);
- CPU: user + system time of the rapt serve process while streaming / wall time (% of a core);
- equality: every served verdict against offline scoring (``Monitor.step``) of the same stream
  as served (reset where rapt serve's watchdog reset it, e.g. when the publisher stalled for more
  than 1.5 periods on a loaded machine), and against scoring each published walk from its start:
  identical ``is_anomaly``, largest relative risk difference.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rapt.robot_io.unitree import g1_mapping

LAGGED = {n for s in g1_mapping().observation if s.lag for n in s.names}


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def run_rate(ckpt: str, eps, rate: float, seconds: float, domain: int) -> dict:
    from rapt.monitor import Monitor
    from rapt.serve.dds import Bus, loopback_env
    from rapt.serve.replay import Replay, VerdictListener

    env = loopback_env(domain)
    os.environ["CYCLONEDDS_URI"] = env["CYCLONEDDS_URI"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "rapt.cli.main", "serve", ckpt, "--dds", "--domain", str(domain),
         "--interface", "lo", "--state-hz", str(rate)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    bus = Bus(domain, "lo")
    rep, lis = Replay(bus), VerdictListener(bus)
    try:
        rep.wait_for_readers(1, timeout_s=60)
        time.sleep(0.5)
        steps_per_ep = eps.obs[0].shape[0]
        n_eps = max(1, int(round(seconds * 50 / steps_per_ep)))
        sent, offline = [], []
        mon = Monitor.from_checkpoint(ckpt)
        c0, w0 = cpu_s(proc.pid), time.monotonic()
        for k in range(n_eps):
            e = k % len(eps)
            pub = rep.run(eps.obs[e], eps.actions[e], eps.dim_names, state_hz=rate)
            sent.append(pub)
            mon.reset()
            offline.append([mon.step(o, a) for o, a in zip(eps.obs[e], eps.actions[e])])
            time.sleep(0.2)
        c1, w1 = cpu_s(proc.pid), time.monotonic()
        time.sleep(0.3)
    finally:
        lis.close()
        proc.terminate()
        tail = proc.communicate(timeout=30)[0]
    # ticks restart per episode in Replay.run: match verdicts to episodes by publish time
    heard = [h for h in lis.heard if not h.verdict.data_quality.startswith(("stale", "crc"))]
    stale = sum(h.verdict.data_quality.startswith("stale") for h in lis.heard
                if sent[0].times_ns[0] <= h.sent_ns <= sent[-1].times_ns[-1])
    # watchdog: from the last state of an episode to the first stale verdict after it
    stale_at = sorted(h.sent_ns for h in lis.heard if h.verdict.data_quality.startswith("stale"))
    watchdog = [(next(t for t in stale_at if t > p.times_ns[-1]) - p.times_ns[-1]) / 1e6
                for p in sent if stale_at and stale_at[-1] > p.times_ns[-1]]
    lagged = [i for i, n in enumerate(eps.dim_names) if n in LAGGED]
    lat, same, rel, scored, resets, steps_seen = [], 0, 0.0, 0, 0, set()
    same_ep, rel_ep = 0, 0.0
    starts = [p.times_ns[0] for p in sent] + [2**63]
    for i, pub in enumerate(sent):
        mine = sorted((h for h in heard if starts[i] <= h.verdict.state_stamp_ns < starts[i + 1]),
                      key=lambda h: h.verdict.state_stamp_ns)
        when = dict(zip(pub.ticks, pub.times_ns))
        step = dict(zip(pub.ticks, pub.steps))
        e = i % len(eps)
        for h in mine:
            v = h.verdict
            s = step[v.state_tick]
            lat.append((h.received_ns - when[v.state_tick]) / 1e6)
            # offline scoring of the stream as served: reset where the watchdog reset it, the
            # lagged last action reading 0 at a segment start (the offline rule at a gap)
            o = eps.obs[e][s].copy()
            if v.t == 0:
                mon.reset()
                resets += 1
                o[lagged] = 0.0
            ws = mon.step(o, eps.actions[e][s])
            same += v.is_anomaly == ws.is_anomaly
            rel = max(rel, abs(v.risk - ws.risk) / max(abs(ws.risk), 1e-9))
            # and against scoring the published walk once from its start (no gaps)
            wf = offline[i][s]
            same_ep += v.is_anomaly == wf.is_anomaly
            rel_ep = max(rel_ep, abs(v.risk - wf.risk) / max(abs(wf.risk), 1e-9))
            scored += 1
            steps_seen.add((i, s))
    lat = np.asarray(lat)
    states = sum(len(p.ticks) for p in sent)
    last = max(heard, key=lambda h: h.verdict.seq).verdict
    return {
        "rate_hz": rate, "episodes": len(sent), "stream_s": round(w1 - w0, 1),
        "states_sent": states, "states_received": int(last.states_received),
        "ticks_expected": n_eps * steps_per_ep, "verdicts_scored": scored,
        "steps_scored": len(steps_seen), "monitor_resets": resets, "stale_verdicts": stale,
        "latency_ms": {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
                       "p99.9": float(np.percentile(lat, 99.9)), "max": float(lat.max())},
        "watchdog_ms": {"median": float(np.median(watchdog)) if watchdog else None,
                        "max": float(max(watchdog)) if watchdog else None,
                        "limit": 1.5 * 1000 / 50},
        "cpu_percent": round(100 * (c1 - c0) / (w1 - w0), 1),
        "identical_to_offline_of_served_stream": f"{same}/{scored}", "max_rel_risk_diff": rel,
        "identical_to_offline_of_whole_walks": f"{same_ep}/{scored}",
        "max_rel_risk_diff_whole_walks": rel_ep,
        "deadline_misses": int(last.deadline_misses), "late_commands": int(last.late_commands),
        "bad_messages": int(last.bad_messages), "serve_tail": tail.strip().splitlines()[-1:],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("episodes")
    ap.add_argument("--rates", default="50,500")
    ap.add_argument("--seconds", type=float, default=60.0, help="Streaming time per rate.")
    ap.add_argument("--domain", type=int, default=91)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    from rapt.data import Episodes

    eps = Episodes.load(a.episodes)
    out = {"machine": os.uname().nodename, "load_before": os.getloadavg(), "runs": []}
    for rate in (float(r) for r in a.rates.split(",")):
        res = run_rate(a.checkpoint, eps, rate, a.seconds, a.domain)
        print(json.dumps(res), flush=True)
        out["runs"].append(res)
    out["load_after"] = os.getloadavg()
    if a.json:
        a.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
