"""The benchmark report: Markdown tables from a results dict, and report.html rendered in headless
Chromium (its figures must decode and the page must not be blank)."""

from __future__ import annotations

import copy
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rapt.bench.report import DASH, markdown_tables, write_report

KEYS = {
    "rapt_fd/hybrid": ("rapt_fd", "hybrid", "RAPT (dynamics) hybrid"),
    "rapt_fd/model_only": ("rapt_fd", "model_only", "RAPT (dynamics) model only"),
    "iforest/hybrid": ("iforest", "hybrid", "Isolation Forest hybrid"),
}
CATEGORIES = ["push", "payload", "motor_failure", "sensor_noise"]
FIGURE_IDS = ["fig-roc", "fig-latency", "fig-categories", "fig-traces", "fig-protocol-b"]


def _ms(xs: list[float]) -> dict[str, float]:
    return {"mean": float(np.mean(xs)), "std": float(np.std(xs))}


def make_results() -> dict:
    """A small results dict in the rapt-bench/1 schema: 2 seeds, 3 detector keys, 4 categories,
    2 example episodes, Protocol B rows. Random numbers: this tests rendering, not results."""
    rng = np.random.default_rng(0)
    seeds = [0, 1]
    runs = []
    for seed in seeds:
        for key in KEYS:
            fpr = np.r_[0.0, np.sort(rng.uniform(0, 1, 8)), 1.0]
            tpr = np.maximum.accumulate(np.clip(fpr + rng.uniform(0, 0.4, fpr.size), 0, 1))
            tp, tn = int(rng.integers(20, 40)), int(rng.integers(20, 30))
            runs.append(
                {
                    "seed": seed,
                    "key": key,
                    "latency_ms": {
                        "median": float(rng.uniform(0.2, 5)),
                        "p99": float(rng.uniform(5, 9)),
                    },
                    "step_auroc": float(rng.uniform(0.6, 0.9)),
                    "episode_auroc": float(rng.uniform(0.7, 1.0)),
                    "safety_score": float(rng.uniform(0.2, 0.8)),
                    "operating_point": {
                        "tp": tp,
                        "fn": 45 - tp,
                        "tn": tn,
                        "fp": 30 - tn,
                        "tpr": tp / 45,
                        "fpr": 1 - tn / 30,
                    },
                    "per_category_tpr": {c: float(rng.uniform(0, 1)) for c in CATEGORIES},
                    "detection_delay": {
                        "median_s": float(rng.uniform(0, 1)),
                        "mean_s": 1.0,
                        "n_detected": tp,
                    },
                    "falls": {
                        "n": 5,
                        "detected_before_fall": float(rng.uniform(0, 1)),
                        "median_lead_s": float(rng.uniform(0, 2)),
                    },
                    "roc": {"fpr": fpr.tolist(), "tpr": tpr.tolist()},
                }
            )
    summary = {}
    for key in KEYS:
        rs = [r for r in runs if r["key"] == key]
        summary[key] = {
            "episode_auroc": _ms([r["episode_auroc"] for r in rs]),
            "step_auroc": _ms([r["step_auroc"] for r in rs]),
            "safety_score": _ms([r["safety_score"] for r in rs]),
            "latency_ms": _ms([r["latency_ms"]["median"] for r in rs]),
            "detection_delay_s": _ms([r["detection_delay"]["median_s"] for r in rs]),
            "fall_detected": _ms([r["falls"]["detected_before_fall"] for r in rs]),
            "fall_lead_s": _ms([r["falls"]["median_lead_s"] for r in rs]),
            "per_category_tpr": {
                c: _ms([r["per_category_tpr"][c] for r in rs]) for c in CATEGORIES
            },
        }
    # a missing value: no fall lead for the Isolation Forest (NaN, as json.dumps writes it)
    summary["iforest/hybrid"]["fall_lead_s"] = {"mean": math.nan, "std": math.nan}
    n = 500
    examples = []
    for ep, (fault, fall) in enumerate([("push", 420), ("sensor_noise", None)]):
        onset = 200
        risk = {}
        for key in KEYS:
            r = rng.uniform(0.05, 0.6, n)
            r[onset:] *= np.linspace(1, rng.uniform(3, 60), n - onset)
            risk[key] = r.tolist()
        examples.append(
            {
                "seed": 0,
                "episode": ep,
                "fault": fault,
                "onset_step": onset,
                "fall_step": fall,
                "dt": 0.02,
                "risk": risk,
            }
        )
    rows = []
    for key in KEYS:
        for cal in ("deployment", "sim"):
            for subset, eps in [
                ("nominal 1 min", 3),
                ("nominal 2 min", 3),
                ("nominal 4 min", 3),
                ("nominal 10 min", 2),
            ]:
                fp = int(rng.integers(0, eps + 1))
                rows.append(
                    {"key": key, "calibration": cal, "subset": subset, "episodes": eps, "tp": 0, "fn": 0,
                     "tn": eps - fp, "fp": fp, "tpr": None, "fpr": fp / eps}
                )  # fmt: skip
            tp = int(rng.integers(10, 20))
            rows.append(
                {"key": key, "calibration": cal, "subset": "anomalous", "episodes": 20, "tp": tp, "fn": 20 - tp,
                 "tn": 0, "fp": 0, "tpr": tp / 20, "fpr": None}
            )  # fmt: skip
    return {
        "schema": "rapt-bench/1",
        "task": "velocity",
        "policy": "ppo",
        "quick": False,
        "seeds": seeds,
        "machine": {
            "cpu": "Test CPU",
            "cores": 2,
            "python": "3.11.9",
            "platform": "Linux-x86_64",
            "torch_threads": 1,
        },
        "command": "rapt bench --task velocity --seeds 2 --out runs/bench",
        "started": "2025-01-01T00:00:00",
        "wall_s": 3725.0,
        "protocol_a": {
            "setup": {
                "train_episodes": 96,
                "val_episodes": 10,
                "calib_episodes": 38,
                "test_nominal": 30,
                "test_faulted": 45,
                "episode_s": 20.0,
                "test_episode_s": 20.0,
                "fpr": 0.005,
                "resolution": 1 / 30,
            },  # fmt: skip
            "detectors": [
                {"key": k, "detector": d, "variant": v, "label": lab}
                for k, (d, v, lab) in KEYS.items()
            ],
            "runs": runs,
            "summary": summary,
            "examples": examples,
        },
        "protocol_b": {
            "domain": {
                "description": "heavier robot, lower friction",
                "mass_scale": 1.15,
                "friction": 0.6,
            },
            "calibration": {"runs": 3, "seconds": 60.0},
            "rows": rows,
        },
    }


def _table(md: str, title: str) -> list[str]:
    """The Markdown table lines that follow the paragraph starting with ``title``."""
    start = md.index(title)
    lines = md[start:].split("\n\n", 2)[1].splitlines()
    assert all(line.startswith("|") for line in lines)
    return lines


def test_markdown_table1_and_categories():
    res = make_results()
    md = markdown_tables(res)
    assert "velocity" in md and "rapt bench --task velocity" in md and "Test CPU" in md
    assert "1 h 2 min" in md
    table1 = _table(md, "**Table 1.")
    assert len(table1) == 2 + len(KEYS)
    for key, (_, _, label) in KEYS.items():
        row = next(line for line in table1 if f"| {label} |" in line or f"| **{label}** |" in line)
        mean = res["protocol_a"]["summary"][key]["episode_auroc"]["mean"]
        std = res["protocol_a"]["summary"][key]["episode_auroc"]["std"]
        assert f"{mean:.3f} ± {std:.3f}" in row
    iforest = next(line for line in table1 if "Isolation Forest hybrid" in line)
    assert iforest.rstrip(" |").endswith(DASH)  # NaN fall lead
    assert "1/test_nominal = 0.033" in md and "allows no false positive" in md
    # per-category: rows are categories, the best of each row in bold
    cats = _table(md, "**TPR per fault category")
    assert [c.split("|")[1].strip() for c in cats[2:]] == CATEGORIES
    for line, c in zip(cats[2:], CATEGORIES):
        best = max(res["protocol_a"]["summary"][k]["per_category_tpr"][c]["mean"] for k in KEYS)
        assert f"**{best:.3f}**" in line
    # Table 2: every key x calibration, the pooled row from the counts
    table2 = _table(md, "**Table 2.")
    assert sum("*all*" in line for line in table2) == 2 * len(KEYS)
    rows = [
        r
        for r in res["protocol_b"]["rows"]
        if r["key"] == "rapt_fd/hybrid" and r["calibration"] == "deployment"
    ]
    tp = sum(r["tp"] for r in rows if r["subset"] == "anomalous")
    fp = sum(r["fp"] for r in rows if r["subset"] != "anomalous")
    start = next(
        i
        for i, line in enumerate(table2)
        if line.startswith("| RAPT (dynamics) hybrid | deployment |")
    )
    pooled = next(line for line in table2[start:] if "*all*" in line)
    assert (
        f"| {tp} |" in pooled
        and f"{100 * tp / 20:.1f}%" in pooled
        and f"{100 * fp / 11:.1f}%" in pooled
    )


def test_partial_results_never_crash(tmp_path):
    res = make_results()
    del res["protocol_b"]
    del res["protocol_a"]["summary"]  # recomputed from the runs
    res["protocol_a"]["runs"][0]["safety_score"] = None
    for r in res["protocol_a"]["runs"]:
        if r["key"] == "iforest/hybrid":
            del r["falls"]
    md = markdown_tables(res)
    iforest = next(line for line in _table(md, "**Table 1.") if "Isolation Forest hybrid" in line)
    assert iforest.split("|")[-3:-1] == [f" {DASH} ", f" {DASH} "]  # no falls: both columns "–"
    safety = [
        r["safety_score"] for r in res["protocol_a"]["runs"][1:] if r["key"] == "rapt_fd/hybrid"
    ]
    assert f"{np.mean(safety):.3f} ± 0.000" in md  # the null seed is left out of the mean
    assert "Protocol B is not in these results" in md and "Table 2." not in md
    assert "RAPT (dynamics) hybrid" in md
    paths = write_report(res, tmp_path)
    page = paths["html"].read_text()
    assert 'id="fig-roc"' in page and 'id="fig-protocol-b"' not in page
    # nearly nothing at all
    for sparse in (
        {},
        {"protocol_a": {"runs": [{"key": "x/hybrid"}]}},
        {"protocol_a": {"examples": [{"risk": {}}]}},
    ):
        md = markdown_tables(sparse)
        assert "RAPT benchmark" in md
        write_report(sparse, tmp_path / "sparse")


def test_cli_rerenders_saved_results(tmp_path):
    """'rapt bench report RESULTS.json --out DIR' writes results.md and report.html there."""
    from typer.testing import CliRunner

    from rapt.cli.main import app

    src = tmp_path / "results.json"
    src.write_text(json.dumps(make_results()))  # NaN is written as NaN, which json reads back
    res = CliRunner().invoke(app, ["bench", "report", str(src), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "results.md").read_text().startswith("# RAPT benchmark")
    assert "report.html" in res.output


def test_cli_names_an_unreadable_results_file(tmp_path):
    """A missing or malformed results.json is a one-line error with exit code 2, no traceback."""
    from typer.testing import CliRunner

    from rapt.cli.main import app

    bad = tmp_path / "results.json"
    bad.write_text("{not json")
    for path in (bad, tmp_path / "missing.json"):
        res = CliRunner().invoke(app, ["bench", "report", str(path)])
        assert res.exit_code == 2 and "cannot read" in res.output and "Traceback" not in res.output


def test_report_parts_share_one_reading_of_the_results():
    """Figures and tables read the runs through rapt.bench.results; method names come from LABELS."""
    from rapt.bench import document, figures, results
    from rapt.bench.config import LABELS

    assert not hasattr(figures, "_runs") and not hasattr(document, "_runs")
    assert figures.runs is results.runs and document.runs is results.runs
    assert not hasattr(document, "_METHODS")
    assert document._method({"detector": "patchad", "label": "x", "key": "k"}) == LABELS["patchad"]


# ----------------------------------------------------------------------------- headless Chromium

_CHECK = """<script>
window.addEventListener("load", function () {
  var out = {};
  document.querySelectorAll("figure[id]").forEach(function (f) {
    var img = f.querySelector("img"), svg = f.querySelector("svg"), r = f.getBoundingClientRect();
    var ok = false, w = 0, h = 0;
    if (img) { ok = img.complete && img.naturalWidth > 0; w = img.naturalWidth; h = img.naturalHeight; }
    else if (svg) { var b = svg.getBoundingClientRect(); ok = b.width > 0 && b.height > 0; w = b.width; h = b.height; }
    f.setAttribute("data-rendered", ok ? "yes" : "no");
    out[f.id] = {decoded: ok, width: w, height: h, shown_width: r.width, shown_height: r.height};
  });
  var pre = document.createElement("pre");
  pre.id = "render-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _run_chromium(exe: str, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    home = tmp / "home"
    home.mkdir(exist_ok=True)
    cmd = [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
           "--no-first-run", "--disable-extensions", "--hide-scrollbars", f"--user-data-dir={tmp / 'profile'}",
           *args]  # fmt: skip
    env = {
        **os.environ,
        "HOME": str(home),
        "XDG_CONFIG_HOME": str(home),
        "XDG_CACHE_HOME": str(home),
    }
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env, check=False)


def test_report_renders_in_headless_chromium(tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium or chromium-browser on PATH (Debian: apt-get install chromium)")
    res = make_results()
    paths = write_report(copy.deepcopy(res), tmp_path / "report")
    page = paths["html"].read_text()
    assert "http://" not in page and "https://" not in page  # self-contained: opens offline
    for fid in FIGURE_IDS:
        assert f'<figure id="{fid}">' in page
    probe = tmp_path / "probe.html"  # the test's copy, with the render check injected
    probe.write_text(page.replace("</body>", _CHECK + "\n</body>"))
    url = probe.as_uri()

    dom = _run_chromium(exe, tmp_path, "--virtual-time-budget=5000", "--dump-dom", url)
    m = re.search(r'<pre id="render-check">(.*?)</pre>', dom.stdout, re.S)
    assert m, f"no render check in the dumped DOM (rc {dom.returncode}): {dom.stderr[-2000:]}"
    check = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert sorted(check) == sorted(FIGURE_IDS)
    for fid, c in check.items():
        assert c["decoded"], f"{fid} did not decode: {c}"
        assert c["width"] > 200 and c["height"] > 100 and c["shown_width"] > 200, (fid, c)

    shot = tmp_path / "shot.png"
    run = _run_chromium(
        exe,
        tmp_path,
        "--window-size=1280,4000",
        "--virtual-time-budget=5000",
        f"--screenshot={shot}",
        url,
    )
    assert shot.exists(), f"no screenshot (rc {run.returncode}): {run.stderr[-2000:]}"
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    assert img.shape[0] >= 3000 and img.shape[1] >= 1200
    rgb = (img[..., :3] * 255).round().astype(np.uint8).reshape(-1, 3)
    packed = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    n_colours = len(np.unique(packed))  # (np.unique(axis=0) takes ~20 s on 5 Mpixel)
    assert n_colours > 200, f"the screenshot looks blank: {n_colours} distinct colours"
    # not just text: a sizeable share of the page is coloured (figure lines, bars)
    saturated = (rgb.max(axis=1).astype(int) - rgb.min(axis=1)) > 60
    assert saturated.mean() > 0.005
