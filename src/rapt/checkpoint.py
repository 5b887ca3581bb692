"""A checkpoint is one directory that rebuilds the monitor on its own. Loading never unpickles.

    CHECKPOINT/
      config.json           schema version, model and training config, dim/action names, dt
      weights.safetensors   network weights and normalisation statistics (float32)
      calibration.json      gate thresholds (absent until calibrated)
      channels.json         channel roles, joints, body parts and declared envelope (optional)
      history.json          training curve
      manifest.json         SHA-256 of every file above, verified on load
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rapt._atomic import atomic_path
from rapt.calibrate.gates import Calibration
from rapt.channels import ChannelSchema
from rapt.data.normalize import Normalizer
from rapt.errors import CheckpointError, ConfigError, NotFittedError
from rapt.model.config import ModelConfig

SCHEMA_VERSION = 1
FILES = (
    "config.json", "weights.safetensors", "calibration.json", "history.json", "channels.json",
)
NORM_KEYS = ("norm.obs_mean", "norm.obs_std", "norm.act_mean", "norm.act_std")


@dataclass
class Checkpoint:
    model: ModelConfig
    weights: dict[str, np.ndarray]
    obs_norm: Normalizer
    dim_names: list[str]
    dt: float
    act_norm: Normalizer | None = None
    action_names: list[str] | None = None
    calibration: Calibration | None = None
    """The gates' thresholds and report (``calibration.json``); None until calibrated."""
    history: list[dict[str, Any]] = field(default_factory=list)
    train_config: dict[str, Any] = field(default_factory=dict)
    channels: ChannelSchema | None = None
    """What each channel is (roles, joints, declared envelope); None when never declared."""

    def channel_schema(self) -> ChannelSchema:
        """The declared schema, or an all-``other`` one without limits when none was declared."""
        if self.channels is not None:
            return self.channels
        return ChannelSchema.unknown(self.dim_names, source="undeclared")

    def with_channels(self, channels: ChannelSchema | None) -> Checkpoint:
        if channels is not None:
            channels.check_names(self.dim_names, where="checkpoint")
        return replace(self, channels=channels)

    def scoring_view(self) -> Checkpoint:
        """This checkpoint with a ``channel_mask`` model reduced to the plain model it is when no
        channel is missing (:func:`rapt.model.config.scoring_view`): what the fused, ONNX, torch
        and saliency backends run. Itself for a model without masking."""
        if not self.model.channel_mask:
            return self
        from rapt.model.config import scoring_view

        model, weights = scoring_view(self.model, self.weights)
        return replace(self, model=model, weights=weights)

    def __post_init__(self) -> None:
        if self.calibration is not None and not isinstance(self.calibration, Calibration):
            self.calibration = Calibration.from_dict(self.calibration)  # the dict of the file

    def with_calibration(self, calibration: Calibration | dict[str, Any]) -> Checkpoint:
        """A copy with ``calibration`` (its own copy: later changes to the argument stay out)."""
        if isinstance(calibration, Calibration):
            calibration = copy.deepcopy(calibration)
        return replace(self, calibration=Calibration.from_dict(calibration))

    def require_calibration(self, where: str | os.PathLike | None = None) -> Calibration:
        """The calibration; a :class:`NotFittedError` that says how to calibrate if none."""
        name = where if where is not None else "checkpoint"
        if self.calibration is None:
            raise NotFittedError(
                f"{name}: checkpoint is not calibrated; run 'rapt calibrate {name} NOMINAL_DATA'"
            )
        return self.calibration

    # ---------------------------------------------------------------- writing
    def save(self, path: str | os.PathLike) -> Path:
        """Write the directory atomically (a temporary directory renamed into place)."""
        from safetensors.numpy import save_file

        path = Path(path)
        tensors = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in self.weights.items()}
        tensors["norm.obs_mean"], tensors["norm.obs_std"] = self.obs_norm.mean, self.obs_norm.std
        if self.act_norm is not None:
            tensors["norm.act_mean"], tensors["norm.act_std"] = self.act_norm.mean, self.act_norm.std
        config = {
            "schema_version": SCHEMA_VERSION,
            "model": self.model.to_dict(),
            "train": self.train_config,
            "dim_names": self.dim_names,
            "action_names": self.action_names,
            "dt": self.dt,
        }
        with atomic_path(path, is_dir=True) as tmp:
            save_file(tensors, str(tmp / "weights.safetensors"), metadata={"schema_version": "1"})
            (tmp / "config.json").write_text(json.dumps(config, indent=2))
            (tmp / "history.json").write_text(json.dumps(self.history))
            if self.calibration is not None:
                (tmp / "calibration.json").write_text(
                    json.dumps(self.calibration.to_dict(), indent=2)
                )
            if self.channels is not None:
                self.channels.save(tmp / "channels.json")
            files = {f: _sha256(tmp / f) for f in FILES if (tmp / f).exists()}
            manifest = {"schema_version": SCHEMA_VERSION, "files": files}
            (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2))
        return path

    # ---------------------------------------------------------------- reading
    @staticmethod
    def load(path: str | os.PathLike) -> Checkpoint:
        """Read and verify a checkpoint directory; every failure names the file and the fix."""
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        path = Path(path)
        if not path.is_dir():
            raise CheckpointError(
                f"{path}: not a checkpoint directory; pass the directory written by 'rapt train'"
            )
        manifest = _read_json(path / "manifest.json")
        if not isinstance(manifest, dict) or not isinstance(manifest.get("files", {}), dict):
            raise CheckpointError(
                f"{path / 'manifest.json'}: expected an object with a 'files' mapping of name to "
                "SHA-256; restore it from the original checkpoint"
            )
        version = manifest.get("schema_version")
        if version != SCHEMA_VERSION:
            raise CheckpointError(
                f"{path}: checkpoint schema version {version!r} is not supported (this rapt reads "
                f"version {SCHEMA_VERSION}); retrain or upgrade rapt-monitor"
            )
        for name, digest in manifest.get("files", {}).items():
            f = path / name
            if not f.exists():
                raise CheckpointError(f"{f}: listed in manifest.json but missing")
            if _sha256(f) != digest:
                raise CheckpointError(
                    f"{f}: SHA-256 does not match manifest.json: the file was modified or "
                    "corrupted; restore it from the original checkpoint"
                )
        for name in FILES:  # a file the manifest does not vouch for is never read
            if (path / name).exists() and name not in manifest.get("files", {}):
                raise CheckpointError(
                    f"{path / name}: present but not listed in manifest.json, so it cannot be "
                    "verified; remove it or re-save the checkpoint"
                )
        for required in ("config.json", "weights.safetensors"):
            if required not in manifest.get("files", {}):
                raise CheckpointError(f"{path}: manifest.json does not list {required}")
        config = _read_json(path / "config.json")
        try:
            tensors = load_file(str(path / "weights.safetensors"))
        except (SafetensorError, OSError, ValueError) as exc:
            raise CheckpointError(
                f"{path / 'weights.safetensors'}: not a valid safetensors file ({exc})"
            ) from exc
        try:
            model = ModelConfig.from_dict(config["model"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{path / 'config.json'}: bad model config ({exc})") from exc
        norm = {k: tensors.pop(k) for k in NORM_KEYS if k in tensors}
        if "norm.obs_mean" not in norm:
            raise CheckpointError(f"{path / 'weights.safetensors'}: normalisation tensors missing")
        calib_file = path / "calibration.json"
        channels = None
        if (path / "channels.json").exists():
            try:
                channels = ChannelSchema.from_dict(
                    _read_json(path / "channels.json"), where=str(path / "channels.json")
                )
                channels.check_names(list(config["dim_names"]), where="checkpoint")
            except ConfigError as exc:
                raise CheckpointError(f"{exc}; re-save the checkpoint with a matching schema") from exc
        calibration = None
        if calib_file.exists():
            try:
                calibration = Calibration.from_dict(_read_json(calib_file), where=str(calib_file))
            except ConfigError as exc:
                raise CheckpointError(f"{exc}; or restore the file from the original checkpoint") from exc
        return Checkpoint(
            model=model,
            weights=tensors,
            obs_norm=Normalizer(norm["norm.obs_mean"], norm["norm.obs_std"]),
            act_norm=Normalizer(norm["norm.act_mean"], norm["norm.act_std"])
            if "norm.act_mean" in norm
            else None,
            dim_names=list(config["dim_names"]),
            action_names=config.get("action_names"),
            dt=float(config["dt"]),
            calibration=calibration,
            history=_read_json(path / "history.json") if (path / "history.json").exists() else [],
            train_config=config.get("train", {}),
            channels=channels,
        )


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path}: missing; the checkpoint is incomplete") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from exc
