"""``rapt explain`` and ``rapt diagnose``: evidence package, ranked causes, HTML report."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.core import TyperGroup

from rapt.cli._common import Commands, console


def _draw_keyframes_with_the_simulator() -> None:
    """Evidence packages of simulator episodes get a picture of the robot (with the sim extra)."""
    from rapt.explain.keyframe import use_renderer

    try:
        from rapt.sim.render import G1Keyframe
    except ImportError:  # the keyframe's note says what is missing
        return
    use_renderer(G1Keyframe())


class _DefaultToRun(TyperGroup):
    """``rapt diagnose DATA INDEX ...`` keeps working: arguments that name no subcommand go to
    ``run``."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


commands = Commands()
"""'rapt explain', added to the top level by :mod:`rapt.cli.main` (``diagnose`` is 'rapt diagnose')."""


@commands.command()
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

    _draw_keyframes_with_the_simulator()
    ev = build_evidence(Checkpoint.load(checkpoint), Episodes.load(data), index, out,
                        SaliencyConfig(window=window, n_steps=steps))
    sal = ev["saliency"]
    console.print(f"detection at step {ev['detection']['step']}; IG onset "
                  f"{sal['onset_before_detection_s']:.2f} s before; completeness error "
                  f"{sal['relative_completeness_error']:.2%}; top "
                  f"{[r['name'] for r in sal['top_dimensions'][:3]]}")
    console.print(f"wrote {out / 'evidence.json'}")


diagnose = Commands(cls=_DefaultToRun, no_args_is_help=True,
                   help="Ranked root causes of a detection; train and evaluate the learned "
                   "classifier on a fault library. 'rapt diagnose DATA INDEX ...' = "
                   "'rapt diagnose run DATA INDEX ...'.")


@diagnose.command("run")
def diagnose_run(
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
    classifier: str = typer.Option("default", help="default (the shipped learned model when "
                                   "installed), a model directory, or none (rubric only)."),
    combine: bool = typer.Option(True, help="Let a confident physical check (frozen, replayed, "
                                 "IMU, lag) decide the first place over the classifier."),
) -> None:
    """Ranked root causes and an HTML report for one detected episode."""
    from rapt.diagnose import diagnose as run_diagnosis
    from rapt.diagnose import load_taxonomy, make_provider
    from rapt.diagnose.combine import DEFAULT_COMBINE
    from rapt.diagnose.report import write_report
    from rapt.explain import load_evidence

    if not (out / "evidence.json").exists():
        from rapt.checkpoint import Checkpoint
        from rapt.data import Episodes
        from rapt.explain import build_evidence

        _draw_keyframes_with_the_simulator()
        build_evidence(Checkpoint.load(checkpoint), Episodes.load(data), index, out)
    ev = load_evidence(out)
    images = [out / ev["figures"][k] for k in ("heatmap", "kinematics", "keyframe")
              if k in ev["figures"]]
    tax = load_taxonomy(taxonomy)
    prov = make_provider(provider, model, base_url, api_key_env, timeout, out_dir=out,
                         taxonomy=tax)
    result = run_diagnosis(ev, prov, tax, images,
                           model=None if classifier == "none" else classifier,
                           combine=DEFAULT_COMBINE if combine else None)
    (out / "diagnosis.json").write_text(json.dumps(result, indent=2))
    report = write_report(ev, result, out, out / "report.html")
    for k, r in enumerate(result["ranking"]):
        p = f" p={r['probability']:.2f}" if "probability" in r else ""
        console.print(f"{k + 1}. [{r['id']}] {r['name']}{p}")
    console.print(f"classifier: {result['classifier']}; confidence: {result['confidence']}")
    if "combination" in result:
        console.print(f"first place: {result['combination']['reason']}")
    for n in result["notes"]:
        console.print(f"note: {n}")
    console.print(f"wrote {report}")

@diagnose.command("library")
def diagnose_library(
    episodes: list[Path] = typer.Argument(..., help="Faulted episode files (rapt sim collect "
                                          "--faults all), all for this split."),
    checkpoint: Path = typer.Option(..., "--checkpoint", "-c", help="Calibrated monitor."),
    library: Path = typer.Option(..., "--library", "-l", help="Library directory."),
    split: str = typer.Option(..., help="Split name: train, val, test, dance, shifted, ..."),
    steps: int = typer.Option(16, help="Integration steps of the saliency."),
    role_map: Path = typer.Option(None, help="JSON {channel: role or {role, joint, axis, group}} "
                                  "for episodes whose channels carry no declared schema."),
    feature_set: str = typer.Option("v1", help="Features to compute: v1 (the shipped models'), "
                                    "v2, all or monitor (docs/explain.md, 'Features across "
                                    "monitors')."),
) -> None:
    """Evidence features of the detected faulted episodes, one split of a fault library."""
    from rapt.checkpoint import Checkpoint
    from rapt.data import Episodes
    from rapt.diagnose.features import FEATURE_SETS
    from rapt.diagnose.library import build_split
    from rapt.explain import SaliencyConfig

    if feature_set not in FEATURE_SETS:
        from rapt.errors import ConfigError

        raise ConfigError(f"--feature-set {feature_set!r}; choose one of {', '.join(FEATURE_SETS)}")
    ckpt = Checkpoint.load(checkpoint)
    channels = None
    if role_map is not None:
        from rapt.channels import ChannelSchema

        names = Episodes.load(episodes[0]).dim_names
        channels = ChannelSchema.from_role_map(names, json.loads(role_map.read_text()),
                                               source=str(role_map))
    s = build_split(library, split, ckpt, [str(p) for p in episodes], channels,
                    SaliencyConfig(n_steps=steps), feature_set=feature_set)
    console.print(f"{split}: {len(s)} detected faulted episodes, {len(s.feature_names)} "
                  f"features -> {library}")

@diagnose.command("refeaturize")
def diagnose_refeaturize(
    library: Path = typer.Option(..., "--library", "-l", help="Fault library directory."),
    split: str = typer.Option(..., help="Split(s) to recompute, comma-separated, globs allowed."),
    feature_set: str = typer.Option("v1", help="v1, v2, all or monitor."),
) -> None:
    """Recompute splits' features from their stored evidence (another feature set, or after the
    features changed), so that every split a model trains on has the same columns."""
    from rapt.diagnose.evaluate import split_names
    from rapt.diagnose.features import FEATURE_SETS
    from rapt.diagnose.library import refeaturize
    from rapt.errors import ConfigError

    if feature_set not in FEATURE_SETS:
        raise ConfigError(f"--feature-set {feature_set!r}; choose one of {', '.join(FEATURE_SETS)}")
    for name in split_names(library, split):
        s = refeaturize(library, name, feature_set)
        console.print(f"{name}: {len(s)} episodes, {len(s.feature_names)} {feature_set} features")

@diagnose.command("train")
def diagnose_train(
    library: Path = typer.Option(..., "--library", "-l", help="Fault library directory."),
    out: Path = typer.Option(..., "--out", "-o", help="Model directory to write."),
    train: str = typer.Option("train", help="Training split(s), comma-separated (globs "
                              "allowed, e.g. 'train-*')."),
    val: str = typer.Option("val", help="Validation split(s) for the temperature."),
    keep_variants: bool = typer.Option(False, help="Also train on the held-out fault "
                                       "variants (default: leave them for evaluation)."),
    implementations: bool = typer.Option(True, help="Train on the second fault implementations "
                                         "a model may see (rapt.diagnose.taxonomy."
                                         "TRAINABLE_ALTERNATIVES) where the library has them; "
                                         "the held-out ones are never trained on."),
    max_iter: int = typer.Option(60, help="Boosting rounds."),
) -> None:
    """Train the learned diagnosis on a fault library (gradient-boosted trees, skops)."""
    from rapt.diagnose.classifier import TrainConfig, fit
    from rapt.diagnose.evaluate import is_held_out_implementation, select_splits, training_split

    tr, va = select_splits(library, train), select_splits(library, val)
    tr, removed = training_split(tr, keep_variants, implementations)
    va = va.subset([not is_held_out_implementation(r) for r in va.rows])
    from rapt.diagnose.library import align

    model = fit(tr.X, tr.labels, tr.feature_names, align(va, tr.feature_names), va.labels,
                TrainConfig(max_iter=max_iter),
                info={"library": str(library), "train": train, "val": val,
                      "n_train": len(tr), "n_val": len(va), "removed": removed,
                      "train_faults": sorted({str(r.get("fault")) for r in tr.rows})})
    model.save(out)
    if removed["implementations"]:
        console.print(f"left out {removed['implementations']} episodes of held-out second fault "
                      "implementations (evaluation only: --variants implementations)")
    console.print(f"trained on {len(tr)} episodes ({len(model.classes)} causes, "
                  f"{len(model.feature_names)} features), temperature "
                  f"{model.temperature:.2f} -> {out}")

@diagnose.command("evaluate")
def diagnose_evaluate(
    library: Path = typer.Option(..., "--library", "-l", help="Fault library directory."),
    split: str = typer.Option("test", help="Split(s) to score, comma-separated, globs allowed."),
    model: Path = typer.Option(None, "--model", "-m", help="Model directory (else the rubric "
                               "only)."),
    variants: str = typer.Option("all", help="all, held_out, standard, implementations (the "
                                 "held-out second implementations of the fault categories, "
                                 "never trained on) or trained_implementations (those a model "
                                 "may train on)."),
    table: bool = typer.Option(True, help="Markdown tables (else JSON)."),
    margin: float = typer.Option(None, help="Combined ranking: the rubric's lead a physical "
                                 "check needs to decide (default: CombineConfig's)."),
    min_check: float = typer.Option(None, help="Combined ranking: the weight the direct "
                                    "physical checks must give that cause (default: "
                                    "CombineConfig's)."),
) -> None:
    """Top-1 / top-3, per-class table and confusion on a library split: the model, the rubric
    and (splits with stored evidence) the two combined."""
    from dataclasses import replace

    from rapt.diagnose.combine import DEFAULT_COMBINE
    from rapt.diagnose.evaluate import evaluate_split, split_markdown

    given = {k: v for k, v in (("margin", margin), ("min_check", min_check)) if v is not None}
    res = evaluate_split(library, split, model, variants, replace(DEFAULT_COMBINE, **given))
    if not table:
        console.print_json(json.dumps(res))
        return
    typer.echo(split_markdown(res))


