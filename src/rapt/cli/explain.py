"""``rapt explain`` and ``rapt diagnose``: evidence package, ranked causes, HTML report."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rapt.cli._common import console, friendly


def register(app: typer.Typer) -> None:
    """Add the ``explain`` and ``diagnose`` commands to ``app``."""

    @app.command()
    @friendly
    def explain(
        data: Path = typer.Argument(..., help="Episode file (.npz, .h5, .parquet or CSV directory)."),
        index: int = typer.Argument(..., help="Episode index in the file."),
        checkpoint: Path = typer.Option(..., "--checkpoint", "-c", help="Calibrated checkpoint."),
        out: Path = typer.Option(..., "--out", "-o", help="Evidence directory to write."),
        window: int = typer.Option(200, help="History window H in steps."),
        steps: int = typer.Option(50, help="Integration steps."),
    ) -> None:
        """Saliency and evidence package (JSON + figures) for one detected episode."""
        from rapt.checkpoint import Checkpoint
        from rapt.data import Episodes
        from rapt.explain import SaliencyConfig, build_evidence

        ev = build_evidence(Checkpoint.load(checkpoint), Episodes.load(data), index, out,
                            SaliencyConfig(window=window, n_steps=steps))
        sal = ev["saliency"]
        console.print(f"detection at step {ev['detection']['step']}; IG onset "
                      f"{sal['onset_before_detection_s']:.2f} s before; completeness error "
                      f"{sal['relative_completeness_error']:.2%}; top "
                      f"{[r['name'] for r in sal['top_dimensions'][:3]]}")
        console.print(f"wrote {out / 'evidence.json'}")

    @app.command()
    @friendly
    def diagnose(
        data: Path = typer.Argument(..., help="Episode file."),
        index: int = typer.Argument(..., help="Episode index in the file."),
        checkpoint: Path = typer.Option(..., "--checkpoint", "-c", help="Calibrated checkpoint."),
        out: Path = typer.Option(..., "--out", "-o",
                                 help="Evidence directory (reused when it holds evidence.json)."),
        provider: str = typer.Option("offline", help="offline, none, openai, anthropic, llama-cpp."),
        model: str = typer.Option(None, help="Model name, or the GGUF path for llama-cpp."),
        base_url: str = typer.Option(None, help="OpenAI-compatible base URL, e.g. "
                                     "http://127.0.0.1:11434/v1 for Ollama."),
        api_key_env: str = typer.Option(None, help="Environment variable holding the API key."),
        timeout: float = typer.Option(60.0, help="Seconds before a provider call is abandoned."),
        taxonomy: Path = typer.Option(None, help="JSON list of causes replacing the default 21."),
    ) -> None:
        """Ranked root causes and an HTML report for one detected episode."""
        from rapt.diagnose import diagnose as run_diagnosis
        from rapt.diagnose import load_taxonomy, make_provider
        from rapt.diagnose.report import write_report
        from rapt.explain import load_evidence

        if not (out / "evidence.json").exists():
            from rapt.checkpoint import Checkpoint
            from rapt.data import Episodes
            from rapt.explain import build_evidence

            build_evidence(Checkpoint.load(checkpoint), Episodes.load(data), index, out)
        ev = load_evidence(out)
        images = [out / ev["figures"][k] for k in ("heatmap", "kinematics", "keyframe")
                  if k in ev["figures"]]
        prov = make_provider(provider, model, base_url, api_key_env, timeout, out_dir=out)
        result = run_diagnosis(ev, prov, load_taxonomy(taxonomy), images)
        (out / "diagnosis.json").write_text(json.dumps(result, indent=2))
        report = write_report(ev, result, out, out / "report.html")
        for k, r in enumerate(result["ranking"]):
            console.print(f"{k + 1}. [{r['id']}] {r['name']}")
        for n in result["notes"]:
            console.print(f"note: {n}")
        console.print(f"wrote {report}")
