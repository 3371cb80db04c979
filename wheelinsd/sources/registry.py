"""The source registry: URI scheme -> source class (python-can's `BACKENDS` model).

Built-in sources are named here as ``"module:Class"`` and imported on first use; third-party
packages add theirs through the entry-point group ``wheelinsd.sources`` (entry point name = the
scheme, value = ``package.module:Class``), and tests or embedding code with `register`. Each
class declares everything about itself (`wheelinsd.sources.base.Source`: ``scheme``,
``target_name``, ``path_target``, ``Params``, ``example``, ``open``), so a new source is one new
file plus one line in `BUILTIN`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import wheelinsd.sources.params as source_params
from wheelinsd.plugins import entry_point_objects, load_target

if TYPE_CHECKING:
    from wheelinsd.sources.base import Source

ENTRY_POINT_GROUP = "wheelinsd.sources"
BUILTIN: dict[str, str] = {
    "serial": "wheelinsd.sources.serial:SerialSource",
    "ble": "wheelinsd.sources.ble:BleSource",
    "replay": "wheelinsd.sources.replay:ReplaySource",
    "sim": "wheelinsd.sources.sim:SimSource",
    "simpair": "wheelinsd.sources.sim_pair:SimPairSource",
}

_classes: dict[str, type[Source]] = {}
_loaded = False


def register(cls: type[Source]) -> type[Source]:
    """Add a source class under its ``scheme`` (replacing one of the same scheme); returns it,
    so it serves as a class decorator. The built-in sources and entry points are loaded first,
    so they keep their order and a registered class can replace one of them."""
    _load()
    _classes[cls.scheme.lower()] = cls
    return cls


def _load() -> None:
    """Import the built-in sources, then the entry points (once)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for target in BUILTIN.values():
        register(load_target(target))  # type: ignore[arg-type]
    for obj in entry_point_objects(ENTRY_POINT_GROUP):
        register(obj)  # type: ignore[arg-type]


def sources() -> dict[str, type[Source]]:
    """Every source class by scheme: the built-in ones first, in `BUILTIN` order."""
    _load()
    return dict(_classes)


def schemes() -> tuple[str, ...]:
    """The URI schemes accepted."""
    return tuple(sources())


def source_class(scheme: str) -> type[Source] | None:
    """The class for ``scheme`` (case-insensitive), None if there is none."""
    return sources().get(scheme.lower())


def help_text() -> str:
    """The source part of `run --help` (lines, for a raw-description formatter): per scheme an
    example URI, what the target is, and each parameter with its range and default."""
    lines = ["Source URIs, SCHEME://TARGET?KEY=VALUE&...:"]
    for cls in sources().values():
        lines.append(f"  {cls.example}  (TARGET: {cls.target_name})")
        for p in source_params.declared(cls.Params):
            lines.append(f"      {p.describe()}")
    return "\n".join(lines)
