"""Reading TOML configuration: one reader for every command, errors that name the file.

The daemon's file has several tables; the offline tools (`replay`, `compare`) read only its
``[filter]`` table, from one or more files (later files win, e.g. a sensor file then a wheel
file) plus ``--set KEY=VALUE`` settings in TOML value syntax.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wheelinsd.errors import UserError
from wheelinsd.io.textfile import read_text


def read_toml(path: str | Path) -> dict[str, Any]:
    """The parsed document; a missing, unreadable, non-UTF-8 or malformed file is a UserError
    naming it (a UTF-8 byte-order mark is accepted, see `wheelinsd.io.textfile`)."""
    name = f"config file {str(path)!r}"
    text = read_text(path, name)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{name}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise UserError(f"{name}: not valid TOML: arrays or tables nested too deeply") from None


def parse_setting(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a TOML value (``0.3``, ``"contact"``, ``[0.0, 0.0, 0.0]``)."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise UserError(f"--set {item!r}: expected KEY=VALUE")
    try:
        return key.strip(), tomllib.loads(f"v = {value}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        raise UserError(f"--set {item[:60]!r}: not a TOML value") from None


def filter_table(paths: Sequence[str | Path] = (), settings: Sequence[str] = ()) -> dict:
    """The merged ``[filter]`` tables of ``paths`` (later files win), then ``settings``."""
    table: dict[str, Any] = {}
    for path in paths:
        document = read_toml(path)
        if "filter" not in document:  # a typo'd table name or the wrong file: nothing applies
            has = [f"[{k}]" if isinstance(v, dict) else f"{k} outside any table"
                   for k, v in document.items()]
            raise UserError(f"config file {str(path)!r}: no [filter] table (it has "
                            f"{', '.join(has) or 'nothing'}); a --config file gives the "
                            "filter's keys in [filter]")
        section = document["filter"]
        if not isinstance(section, dict):
            raise UserError(f"config file {str(path)!r}: [filter] must be a table")
        table.update(section)
    table.update(parse_setting(item) for item in settings)
    return table
