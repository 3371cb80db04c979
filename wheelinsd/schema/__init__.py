"""Typed contracts between the parts: configuration tables (msgspec Structs, `tables`), the
counters that make up the health message (`counters`) and the statuses (`status`).

Shared types (layer 2): imports only the standard library, msgspec, `wheelinsd.bounds` and
`wheelinsd.errors`. Why msgspec: docs/contracts.md, "Schema layer".
"""

from wheelinsd.schema.counters import (
    CoreCounters,
    DecoderCounters,
    IngestCounters,
    SessionCounters,
)
from wheelinsd.schema.status import FilterStatus, HeadingReference, RecorderState
from wheelinsd.schema.tables import Table, bounds, load, ranged

__all__ = ["CoreCounters", "DecoderCounters", "FilterStatus", "HeadingReference", "IngestCounters",
           "RecorderState", "SessionCounters", "Table", "bounds", "load", "ranged"]
