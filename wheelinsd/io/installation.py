"""A capture's installation: the FilterConfig keys that describe the vehicle and the module, each
with where its value came from (firmware_protocol/SPEC.md, "Installation record").

Writers (`wheelinsd sim`, `wheelinsd import`, the daemon's recorder) put a versioned record into
the capture metadata with `record()`. Readers (`replay`, `compare`, `calibrate`, the daemon's
`replay://` and `sim://` sources) layer it under the `--config` files and `--set` settings
(`for_capture()`, `Resolved`), print one line saying where each value came from, warn where an
explicit value overrides the capture's, and warn once when there is no record and built-in
defaults are used: a 0.097 m robot wheel applied to a 0.3 m car wheel is a 3x short path, never
a silent one.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from wheelinsd.core.config import INSTALLATION_KEYS, FilterConfig
from wheelinsd.errors import ConfigError, UserError

if TYPE_CHECKING:
    from firmware_protocol import DeviceInfo
    from wheelinsd.io.capture_files import CaptureData
    from wheelinsd.io.recording import Recording

METADATA_KEY = "installation"
VERSION = 1
"""Version of the record's layout and of its keys' meaning; a new key is not a new version."""


def keys() -> tuple[str, ...]:
    """The installation keys this version knows: `INSTALLATION_KEYS` that are FilterConfig
    fields, in that order."""
    fields = set(FilterConfig.__struct_fields__)
    return tuple(k for k in INSTALLATION_KEYS if k in fields)


def record(values: Mapping[str, Any], provenance: Mapping[str, str] | str) -> dict | None:
    """The metadata record of `values` (installation keys only, checked by FilterConfig), each
    with its provenance (one string for all, or one per key); None when there are no values."""
    unknown = sorted(set(values) - set(keys()))
    if unknown:
        raise ValueError(f"not installation keys: {', '.join(unknown)}")
    if not values:
        return None
    FilterConfig.from_mapping(dict(values))
    origin = (lambda k: provenance) if isinstance(provenance, str) else provenance.__getitem__
    return {"version": VERSION,
            "keys": {k: {"value": _json(values[k]), "from": str(origin(k))}
                     for k in keys() if k in values}}


@dataclass(frozen=True)
class Layer:
    """One source of [filter] values: `label` names it in messages (a file, "--set"), and
    `provenance` is what a new record says each value came from."""

    label: str
    values: Mapping[str, Any]
    provenance: Mapping[str, str]
    missing: str = ""
    """For a capture without a (non-empty) record: why, for the warning."""
    notes: tuple[str, ...] = ()


def capture_layer(name: str, metadata: Mapping[str, Any], raw: bool = False) -> Layer:
    """The installation record of a capture's metadata; a malformed record, or a version this
    reader does not know, raises UserError naming the file."""
    label = str(name)
    if raw:
        return Layer(label, {}, {}, missing=f"{label} is a raw dump (no metadata, so no "
                                            "installation record)")
    rec = metadata.get(METADATA_KEY)
    if rec is None:
        return Layer(label, {}, {}, missing=f"{label} has no installation record (written "
                                            "before captures carried one, or by a writer "
                                            "that knew none)")
    where = f"{label}: installation record"
    if not isinstance(rec, Mapping) or not isinstance(rec.get("keys"), Mapping):
        raise UserError(f"{where}: expected an object with \"version\" and \"keys\"")
    version = rec.get("version")
    if version != VERSION:
        raise UserError(f"{where}: version {version!r} is not supported (this reader reads "
                        f"version {VERSION})")
    known = set(keys())
    values: dict[str, Any] = {}
    provenance: dict[str, str] = {}
    notes = []
    for key, entry in rec["keys"].items():
        if not (isinstance(entry, Mapping) and "value" in entry
                and isinstance(entry.get("from"), str)):
            raise UserError(f"{where}: key {key!r}: expected {{\"value\": ..., \"from\": "
                            f"\"...\"}}, got {entry!r}")
        if key not in known:
            notes.append(f"{where}: key {key!r} (value {entry['value']!r}, from "
                         f"{entry['from']}) is not known to this version of wheelinsd; ignored")
            continue
        values[key] = entry["value"]
        provenance[key] = entry["from"]
    try:
        checked = FilterConfig.from_mapping(values)
    except ConfigError as exc:
        raise UserError(f"{where}: {exc}") from None
    values = {k: getattr(checked, k) for k in values}
    missing = "" if values else f"{label}'s installation record holds no keys"
    return Layer(label, values, provenance, missing=missing, notes=tuple(notes))


def with_device(base: Layer | None, info: DeviceInfo | None,
                label: str = "the device") -> Layer | None:
    """``base`` with what a DeviceInfo states about its own data (protocol 1.1 `imu_sample`,
    provenance "device"). The device's word fills a key the record lacks or holds only as a
    default; a record value that someone set (the writer's config, the simulator) stays, with a
    note when the device says otherwise (firmware that misreports is the user's to overrule)."""
    stated = None if info is None else info.imu_sample
    if stated is None or "imu_sample" not in keys():
        return base
    if base is None:
        return Layer(label, {"imu_sample": stated}, {"imu_sample": "device"})
    recorded = base.values.get("imu_sample")
    if recorded is None or base.provenance.get("imu_sample") == "default":
        return dataclasses.replace(base, values={**base.values, "imu_sample": stated},
                                   provenance={**base.provenance, "imu_sample": "device"})
    if recorded == stated:
        return base
    note = (f"{base.label}: the device says its samples are imu_sample {stated!r}; using the "
            f"installation record's {recorded!r} ({base.provenance.get('imu_sample', '?')})")
    return dataclasses.replace(base, notes=(*base.notes, note))


def config_layers(paths: Sequence[str | Path] = (), settings: Sequence[str] = ()) -> list[Layer]:
    """One layer per `--config` file's [filter] table, then one for the `--set` settings."""
    from wheelinsd.io.tomlfile import filter_table

    layers = []
    for path in paths:
        table = filter_table([path])
        layers.append(Layer(str(path), table, dict.fromkeys(table, f"config:{path}")))
    if settings:
        table = filter_table((), settings)
        layers.append(Layer("--set", table, dict.fromkeys(table, "set")))
    return layers


@dataclass
class Resolved:
    """The [filter] table of a base (a capture's or scenario's installation) under explicit
    layers, later winning; says where every installation value came from."""

    base: Layer | None
    layers: list[Layer] = field(default_factory=list)
    hint: str = "--config or --set"

    @property
    def table(self) -> dict[str, Any]:
        """The merged [filter] table."""
        merged: dict[str, Any] = {}
        for layer in self._all():
            merged.update(layer.values)
        return merged

    def origin(self, key: str) -> Layer | None:
        """The layer that sets `key` (the last one), None for the built-in default."""
        return next((la for la in reversed(self._all()) if key in la.values), None)

    def where(self, key: str) -> str:
        """Where `key`'s value came from, as the messages say it: "c.wcap: sim", a config
        file, "--set" or "built-in default"."""
        layer = self.origin(key)
        if layer is None:
            return "built-in default"
        if layer is self.base:
            return f"{layer.label}: {layer.provenance.get(key, '?')}"
        return layer.label

    def with_device(self, info: DeviceInfo | None) -> Resolved:
        """The same layers with a live device's DeviceInfo folded into the base (`with_device`)."""
        return dataclasses.replace(self, base=with_device(self.base, info))

    def config(self, **overrides: Any) -> FilterConfig:
        """FilterConfig of the table and `overrides` that are not None; a bad value raises
        ConfigError naming the file (or --set) it came from."""
        table = self.table
        given = {k: v for k, v in overrides.items() if v is not None}
        table.update(given)
        try:
            return FilterConfig.from_mapping(table)
        except ConfigError as exc:
            layer = self.origin(exc.key) if exc.key not in given else None
            if layer is None or layer is self.base:
                raise
            where = "--set" if layer.label == "--set" else f"{layer.label}: [filter]"
            raise ConfigError(exc.key, f"{where} {exc.problem}") from None

    def record(self, include_defaults: bool = False) -> dict | None:
        """The installation record for a capture written with this configuration; with
        `include_defaults` the keys nobody set are recorded too, as "default"."""
        config = self.config()
        values, provenance = {}, {}
        for key in keys():
            layer = self.origin(key)
            if layer is None and not include_defaults:
                continue
            values[key] = getattr(config, key)
            provenance[key] = "default" if layer is None else layer.provenance[key]
        return record(values, provenance)

    def summary(self) -> str:
        """Every installation value with where it came from, grouped by origin (the built-in
        defaults are left to the warning when the base has no record)."""
        config = self.config()
        items, defaulted = [], []
        for key in keys():
            shown = f"{key} {_show(getattr(config, key))}"
            if self.origin(key) is None:
                defaulted.append(shown)
            else:
                items.append((self.where(key), shown))
        text = grouped(items)
        if defaulted and not self._warn_missing():
            text += ("; " if text else "") + "built-in defaults: " + ", ".join(defaulted)
        return text or "none recorded or given"

    def warnings(self) -> list[str]:
        """One warning per override of the base's value and per ignored key of its record,
        and one for a base without a record, naming the built-in defaults used."""
        base = self.base
        if base is None:
            return []
        config = self.config()
        out = list(base.notes)
        for key, value in base.values.items():
            layer = self.origin(key)
            if layer is not base and not _same(value, getattr(config, key)):
                out.append(f"{key} {_show(getattr(config, key))} from "
                           f"{layer.label if layer else 'the built-in default'} overrides "
                           f"{_show(value)} of {base.label} ({base.provenance.get(key, '?')})")
        if self._warn_missing():
            defaulted = ", ".join(f"{k} {_show(getattr(config, k))}" for k in keys()
                                  if self.origin(k) is None)
            out.append(f"{base.missing}; using the built-in defaults {defaulted} (give the "
                       f"installation with {self.hint})")
        return out

    def lines(self) -> list[str]:
        """The `installation:` line, then the warnings, as the offline commands print them."""
        return [f"installation: {self.summary()}", *(f"warning: {w}" for w in self.warnings())]

    def _warn_missing(self) -> bool:
        return (self.base is not None and bool(self.base.missing)
                and any(self.origin(k) is None for k in keys()))

    def report(self, stream: TextIO | None = None) -> None:
        """Print `lines()` to `stream` (default stderr)."""
        for line in self.lines():
            print(line, file=stream or sys.stderr)

    def _all(self) -> list[Layer]:
        return ([self.base] if self.base is not None else []) + list(self.layers)


def for_capture(data: Recording | CaptureData, paths: Sequence[str | Path] = (),
                settings: Sequence[str] = ()) -> Resolved:
    """The installation of a loaded recording (`wheelinsd.io.recording.Recording`, or a
    capture's `wheelinsd.io.capture_files.CaptureData`) under
    `--config` files and `--set` settings."""
    base = capture_layer(data.path, data.metadata, raw=data.kind == "raw")
    return Resolved(with_device(base, data.device_info), config_layers(paths, settings))


def record_for_import(paths: Sequence[str | Path], settings: Sequence[str]
                      ) -> tuple[dict | None, str]:
    """The installation record an import writes from its --config files and --set values,
    and the line saying what it holds. Keys of a --config file that are no installation keys
    are named and not recorded; such a key given with --set is refused (it would have no
    effect)."""
    resolved = Resolved(None, config_layers(paths, settings))
    resolved.config()
    known = set(keys())
    for layer in resolved.layers:
        if layer.label == "--set" and (extra := sorted(set(layer.values) - known)):
            raise UserError(f"--set {', '.join(extra)}: not an installation key, so it would "
                            f"not be recorded; installation keys: {', '.join(sorted(known))}")
    skipped = sorted({k for layer in resolved.layers for k in layer.values} - known)
    rec = resolved.record()
    if rec is None:
        line = ("installation: none recorded (replays will use the built-in defaults unless "
                "given --config or --set)")
    else:
        line = f"installation recorded: {describe(rec)}"
    if skipped:
        line += f"; not recorded (not installation keys): {', '.join(skipped)}"
    return rec, line


def grouped(items: Sequence[tuple[str, str]]) -> str:
    """``(origin, "key value")`` pairs as "k v, k v (origin); k v (other origin)", in the
    order each origin first appears."""
    groups: dict[str, list[str]] = {}
    for origin, shown in items:
        groups.setdefault(origin, []).append(shown)
    return "; ".join(f"{', '.join(shown)} ({origin})" for origin, shown in groups.items())


def describe(rec: Mapping[str, Any] | None) -> str:
    """A record as the importers report it: values grouped by their provenance."""
    if not rec:
        return "none"
    return grouped([(v["from"], f"{k} {_show(v['value'])}") for k, v in rec["keys"].items()])


def _json(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _show(value: Any) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) or isinstance(b, list | tuple):
        return (isinstance(a, list | tuple) and isinstance(b, list | tuple) and len(a) == len(b)
                and all(_same(x, y) for x, y in zip(a, b, strict=True)))
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b
