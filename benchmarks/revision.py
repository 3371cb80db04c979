"""Modules of the project as they were at an earlier git revision, beside today's, in one process.

An old module imports its own package's modules, many of which have moved or changed since, so
it is imported with that revision's whole packages (`git archive REV`), and today's modules are
put back afterwards: the old objects keep their own modules through their globals.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("wheelinsd", "firmware_protocol")


def _ours(name: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in PACKAGES)


def import_at(rev: str, *names: str) -> list[ModuleType]:
    """Modules `names` (dotted) of revision `rev`; raises SystemExit naming a missing one."""
    tree = Path(tempfile.mkdtemp())
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *PACKAGES], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    today = {k: v for k, v in sys.modules.items() if _ours(k)}
    for k in today:
        del sys.modules[k]
    sys.path.insert(0, str(tree))
    try:
        modules = []
        for name in names:
            try:
                modules.append(importlib.import_module(name))
            except ModuleNotFoundError as exc:
                raise SystemExit(f"no {name} at revision {rev}: {exc}") from exc
        return modules
    finally:
        sys.path.remove(str(tree))
        for k in [k for k in sys.modules if _ours(k)]:
            del sys.modules[k]
        sys.modules.update(today)
