"""The evidence package of a detected episode, and the CLI from explain to report."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rapt.data.synthetic import generate_oscillators
from rapt.diagnose import build_prompt, load_taxonomy
from rapt.explain import build_evidence, load_evidence


@pytest.fixture(scope="module")
def bias_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("eps") / "bias.npz"
    generate_oscillators(2, 10.0, "bias", seed=7).save(path)
    return path


def test_package_written_and_ground_truth_kept_out_of_prompt(dynamics_ckpt, tmp_path):
    """JSON + heatmap + kinematics are written; the prompt never contains the fault label."""
    eps = generate_oscillators(1, 10.0, "bias", seed=7)
    ev = build_evidence(dynamics_ckpt, eps, 0, tmp_path)
    assert (tmp_path / "heatmap.png").stat().st_size > 5000
    assert (tmp_path / "kinematics.png").stat().st_size > 5000
    again = load_evidence(tmp_path)
    assert again["detection"]["step"] == ev["detection"]["step"]
    assert again["detection"]["gates"]["local"][0]["name"] == eps.dim_names[eps.meta[0]["channel"]]
    assert again["ground_truth"]["fault"] == "bias"
    prompt = build_prompt(again, load_taxonomy())
    assert "ground_truth" not in prompt and '"bias"' not in prompt


def test_cli_explain_diagnose_report(dynamics_dir, bias_file, tmp_path):
    """`explain` then `diagnose` (offline, no network) produce a report with figures and causes."""
    script = "from rapt.cli.main import app; app()"
    out = tmp_path / "ev"
    base = [sys.executable, "-c", script]
    r = subprocess.run(base + ["explain", str(bias_file), "0", "-c", str(dynamics_dir), "-o",
                               str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(base + ["diagnose", str(bias_file), "0", "-c", str(dynamics_dir), "-o",
                               str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64") == 2
    ranking = json.loads((out / "diagnosis.json").read_text())["ranking"]
    assert len(ranking) == 3 and ranking[0]["name"] in html
