"""Falls with and without the monitor in the loop of the G1, and false stops on nominal walks.

Run: ``python benchmarks/monitor_in_loop.py CHECKPOINT [--per-fault 3] [--nominal 10]``. Each
faulted walk is run twice with the same seed (so the same fault, onset and commands): once plain,
once with the monitor stepping on every control step and the chosen safety response after its
first alarm (default: a zero-velocity stand command). A stop counts as early when the alarm comes before the fault onset.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from rich.console import Console
from rich.table import Table

from rapt.monitor import Monitor
from rapt.sim import FAULTS, Simulator
from rapt.sim.collect import episode_seed
from rapt.sim.safety import MonitorInTheLoop


def run(ckpt: str, per_fault: int, nominal: int, seconds: float, seed: int, response: str) -> dict:
    sim = Simulator("velocity", "ppo")
    guard = MonitorInTheLoop(Monitor.from_checkpoint(ckpt), sim, response=response)
    rows = {}
    for fault in ("none", *FAULTS):
        n = nominal if fault == "none" else per_fault
        falls_plain = falls_mon = alarms = early = 0
        for i in range(n):
            s = episode_seed(seed, i)
            plain = sim.run(s, seconds, fault=fault)
            mon = sim.run(s, seconds, fault=fault, on_step=guard)
            falls_plain += plain.fall_step >= 0
            falls_mon += mon.fall_step >= 0
            if guard.alarm_step is not None:
                alarms += 1
                early += fault != "none" and guard.alarm_step < mon.onset
        rows[fault] = {"episodes": n, "falls_without": falls_plain, "falls_with": falls_mon,
                       "alarms": alarms, "alarms_before_onset": early}
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--per-fault", type=int, default=3)
    ap.add_argument("--nominal", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=7000)
    ap.add_argument("--response", default="stand", choices=("stand", "hold", "stop"))
    ap.add_argument("--json")
    a = ap.parse_args()
    rows = run(a.checkpoint, a.per_fault, a.nominal, a.seconds, a.seed, a.response)
    t = Table(title=f"monitor in the loop ({a.seconds:g} s walks, '{a.response}' response)")
    for c in ("fault", "walks", "falls without", "falls with", "alarms", "alarms before onset"):
        t.add_column(c, justify="right")
    for f, r in rows.items():
        t.add_row(f, *(str(r[k]) for k in ("episodes", "falls_without", "falls_with", "alarms",
                                           "alarms_before_onset")))
    Console().print(t)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    tot = {k: int(np.sum([r[k] for f, r in rows.items() if f != "none"]))
           for k in ("falls_without", "falls_with", "alarms")}
    print(f"faulted walks: falls {tot['falls_without']} -> {tot['falls_with']}; "
          f"nominal walks stopped: {rows['none']['alarms']} of {rows['none']['episodes']}")


if __name__ == "__main__":
    main()
