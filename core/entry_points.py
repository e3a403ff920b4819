"""Entry points: ``"module:attr"`` strings, imported only when they are used.

Registries (the task registry, the method registry, the policy loaders) name what they build by
entry point, so listing them imports nothing heavy; records keep the same strings, so a record
names the code that made it.
"""

from __future__ import annotations

import importlib
from typing import Any


def load_entry_point(entry_point: str) -> Any:
    """Import ``"module:attr"`` and return the attribute."""
    mod_name, _, attr = entry_point.partition(":")
    module = importlib.import_module(mod_name)
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ImportError(f"entry point {entry_point!r}: module {mod_name} has no {attr!r}") from None
