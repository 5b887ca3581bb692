"""One ``from_dict`` policy for the frozen dataclass configs: unknown keys are refused by name.

A typo in a config file (``"embed_dims": 128``) must not silently fall back to the default, so
every config's ``from_dict`` goes through :func:`config_from_dict`; the values themselves are then
checked by the config's own ``__post_init__``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any, TypeVar

from rapt.errors import ConfigError

T = TypeVar("T")


def config_from_dict(cls: type[T], d: Mapping[str, Any], what: str) -> T:
    """``cls(**d)`` for a dataclass ``cls``; a :class:`ConfigError` that names every unknown key
    (and the known ones), a missing required field or a non-mapping ``d``."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"{what} must be a mapping of field name to value, got {type(d).__name__}")
    known = [f.name for f in fields(cls) if f.init]  # type: ignore[arg-type]
    unknown = sorted(str(k) for k in set(d) - set(known))
    if unknown:
        raise ConfigError(
            f"unknown {what} keys {unknown}; known: {', '.join(known)}; remove them or fix the "
            "spelling"
        )
    try:
        return cls(**d)
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{what}: {exc}") from exc
