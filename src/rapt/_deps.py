"""Optional stacks live behind extras; this helper fails with the install command."""

from __future__ import annotations

import importlib
from types import ModuleType

from rapt.errors import MissingDependencyError


def require(module: str, extra: str, purpose: str | None = None) -> ModuleType:
    """Import ``module`` or raise an error that names the extra to install.

    Args:
        module: importable module name, e.g. ``"torch"``.
        extra: the rapt-monitor extra that provides it, e.g. ``"train"``.
        purpose: what needs it, used in the message.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        what = purpose or f"this feature of rapt ({module})"
        raise MissingDependencyError(
            f"{module} is needed for {what}: pip install 'rapt-monitor[{extra}]'"
        ) from exc
