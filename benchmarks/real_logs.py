"""False alarms and faults caught on real robot logs, as a new user runs them.

Run: ``python benchmarks/real_logs.py [--logs DIR] [--out runs/real_logs] [--json FILE]``

For each log (the Jackal and Husky ROS 1 bags in ``../shared/data/real_logs``, BSD): ``rapt train``
on the first part with the CLI's defaults, ``rapt calibrate-logs`` on the next part, then, on the
held-out rest that neither saw:

- the share of nominal steps that alarm (``rapt score``), with the alarm events;
- the calibration's own cross-validated rate and bound, beside the held-out rate and its bound,
  and whether each lies within the other's bound;
- an injected gyro bias (0.3 rad/s on z) and a frozen channel (the gyro held at its last value),
  each from the middle of the held-out part: caught or not, and the delay.

Every number comes from the commands a user would type; the faults are injected into a copy of the
decoded streams. The split points are fixed below; nothing was tuned on the held-out parts.
"""

from __future__ import annotations

import argparse
import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

MAPPINGS = Path(__file__).resolve().parents[1] / "examples/mappings"
# name: (file, mapping, train end s, calibration end s, piece length s)
LOGS = {
    "jackal": ("jackal_test2.bag", MAPPINGS / "jackal.yaml", 30.0, 45.0, 5.0),
    "husky": ("husky_test1.bag", MAPPINGS / "husky.yaml", 200.0, 300.0, 20.0),
}


def rapt(*args) -> str:
    r = subprocess.run([sys.executable, "-m", "rapt.cli.main", *map(str, args)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"rapt {' '.join(map(str, args))} failed:\n{r.stdout}\n{r.stderr}")
    return r.stdout


def detect(ckpt, mapping, streams, start_s):
    """(log seconds, is_anomaly) of the streams from ``start_s`` through the monitor."""
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.monitor import Monitor
    from rapt.robot_io.resample import resample
    from rapt.robot_io.score import stream_verdicts

    ck = Checkpoint.load(ckpt)
    res = resample(streams, mapping, ck.dt, order=(ck.dim_names, None), start_s=start_s)
    verdicts = stream_verdicts(Monitor.from_checkpoint(ckpt, check_staleness=True), res)
    t = np.concatenate([res.seconds(x) for x in res.tick_ns])
    return t, np.array([v.is_anomaly for seg in verdicts for v in seg])


def inject(streams, t0_ns, onset_s, kind):
    """A copy of the decoded streams with a fault on the IMU's angular velocity from onset_s."""
    out = copy.deepcopy(streams)
    for s in out:
        if s.source.topic != "/imu/data" or s.source.fields != ["angular_velocity"]:
            continue
        at = s.times >= t0_ns + int(onset_s * 1e9)
        if kind == "gyro_bias":
            s.values[at, 2] += 0.3
        else:  # frozen: the last value before the onset, held
            s.values[at] = s.values[np.flatnonzero(~at)[-1]]
    return out


def run_log(name, logs: Path, out: Path) -> dict:
    from rapt.calibrate.alarms import poisson_upper
    from rapt.robot_io.extract import read_streams
    from rapt.robot_io.mapping import load_mapping

    file, m_src, train_end, cal_end, piece = LOGS[name]
    log = logs / file
    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    m_path = work / "mapping.yaml"
    m_path.write_text(m_src.read_text())
    ckpt = work / "ckpt"
    train_out = rapt("train", log, "-m", m_path, "--end", train_end, "--chunk-s", piece,
                     "--seed", 0, "-o", ckpt)
    cal_json = work / "cal.json"
    cal_out = rapt("calibrate-logs", ckpt, log, "-m", m_path, "--start", train_end, "--end",
                   cal_end, "--chunk-s", piece, "--json", cal_json)
    summary = work / "score.json"
    rapt("score", ckpt, log, "-m", m_path, "--start", cal_end, "--json", summary)
    s = json.loads(summary.read_text())
    cal = json.loads(cal_json.read_text())

    held_h = s["steps"] / float(load_mapping(m_path).rate_hz) / 3600.0
    held_rate = s["alarm_events"] / held_h
    held_upper = poisson_upper(s["alarm_events"], held_h)

    mapping = load_mapping(m_path)
    streams = read_streams(log, mapping)
    t0 = min(int(x.times[0]) for x in streams if x.times.size)
    t_end = max(int(x.times[-1]) for x in streams if x.times.size)
    onset = cal_end + 0.5 * ((t_end - t0) / 1e9 - cal_end)
    faults = {}
    for kind in ("gyro_bias", "frozen_gyro"):
        t, flags = detect(ckpt, mapping, inject(streams, t0, onset, kind), cal_end)
        before, after = flags[t < onset], flags[t >= onset]
        hit = np.flatnonzero(after)
        faults[kind] = {"caught": bool(hit.size), "delay_s": float(t[t >= onset][hit[0]] - onset)
                        if hit.size else None, "alarms_before_onset": int(before.sum())}
    return {
        "log": file, "train_s": train_end, "calibration_s": cal_end - train_end,
        "held_out_s": round(s["steps"] / float(mapping.rate_hz), 1),
        "held_out_steps": s["steps"], "anomalous_fraction": s["anomalous_fraction"],
        "alarm_events": s["alarm_events"],
        "calibration": {k: cal.get(k) for k in ("chunks", "cv_false_alarms", "false_alarms_per_hour",
                                               "false_alarms_per_hour_upper", "target_per_hour")},
        "held_out_per_hour": held_rate, "held_out_per_hour_upper": held_upper,
        # each rate within the other's upper bound
        "rates_agree": bool(held_rate <= cal["false_alarms_per_hour_upper"]
                            and cal["false_alarms_per_hour"] <= held_upper),
        "faults": faults, "train_tail": train_out.strip().splitlines()[-12:],
        "calibrate_tail": cal_out.strip().splitlines()[-8:],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/real_logs")
    ap.add_argument("--out", type=Path, default=Path("runs/real_logs"))
    ap.add_argument("--only", nargs="*", default=list(LOGS))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    rows = {name: run_log(name, a.logs, a.out) for name in a.only}
    print(f"{'log':8} {'train':>6} {'calib':>6} {'held-out':>9} {'anomalous':>10} {'events':>6}"
          f" {'held-out /h (bound)':>20} {'cross-val. /h (bound)':>22} {'agree':>6}"
          f" {'gyro bias':>10} {'frozen gyro':>12}")
    for name, r in rows.items():
        f, c = r["faults"], r["calibration"]
        cell = {k: f"{f[k]['delay_s']:.2f} s" if f[k]["caught"] else "missed" for k in f}
        print(f"{name:8} {r['train_s']:6.0f} {r['calibration_s']:6.0f} {r['held_out_s']:9.1f} "
              f"{100 * r['anomalous_fraction']:9.2f}% {r['alarm_events']:6d} "
              f"{r['held_out_per_hour']:>9.0f} ({r['held_out_per_hour_upper']:>7.0f}) "
              f"{c['false_alarms_per_hour']:>10.0f} ({c['false_alarms_per_hour_upper']:>8.0f}) "
              f"{'yes' if r['rates_agree'] else 'no':>6} "
              f"{cell['gyro_bias']:>10} {cell['frozen_gyro']:>12}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rows, indent=2, default=str))


if __name__ == "__main__":
    main()
