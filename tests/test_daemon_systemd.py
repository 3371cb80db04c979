"""The shipped units pass `systemd-analyze verify` with no warning about their own lines, and
match what the README installs: the program, the documentation, the network and device rules."""

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from wheelinsd.daemon import config as daemon_config

ROOT = Path(__file__).resolve().parents[1]
SYSTEMD = ROOT / "systemd"
ANALYZE = shutil.which("systemd-analyze")
UNITS = ("wheelinsd.service", "wheelinsd@.service")
PROGRAM = "/opt/wheelinsd/bin/wheelinsd"
"""Where the README's install steps put the program (a venv under /opt)."""


def directives(name, key):
    """Values of `key=` lines of a unit (comments skipped)."""
    return [line.split("=", 1)[1] for line in (SYSTEMD / name).read_text().splitlines()
            if line.startswith(f"{key}=")]


def readme_install_steps():
    """The shell block of the README's section on running under systemd."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Running it under systemd", 1)[1].split("\n## ", 1)[0]
    return "\n".join(re.findall(r"```sh\n(.*?)```", section, flags=re.S))


def prepared(tmp_path, name):
    """A copy whose ExecStart points at this interpreter (verify needs an existing binary)."""
    text = (SYSTEMD / name).read_text()
    assert f"ExecStart={PROGRAM} run" in text
    text = text.replace(PROGRAM, f"{sys.executable} -m wheelinsd")
    (tmp_path / name).write_text(text)
    return tmp_path / name


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")
@pytest.mark.parametrize("name, unit", [("wheelinsd.service", "wheelinsd.service"),
                                        ("wheelinsd@.service", "wheelinsd@left-rear.service")])
def test_unit_verifies_cleanly(tmp_path, name, unit):
    prepared(tmp_path, name)
    result = subprocess.run([ANALYZE, "verify", f"./{unit}"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=60)
    own = [line for line in result.stderr.splitlines() if name.split("@")[0] in line]
    assert result.returncode == 0, result.stderr
    assert own == []


def test_units_run_unprivileged_as_notify_with_a_watchdog():
    for name in ("wheelinsd.service", "wheelinsd@.service"):
        text = (SYSTEMD / name).read_text()
        for line in ("Type=notify", "DynamicUser=yes", "SupplementaryGroups=dialout",
                     "NoNewPrivileges=yes", "ProtectSystem=strict", "CapabilityBoundingSet=\n",
                     "WatchdogSec=", "RestartPreventExitStatus=2", "StateDirectory=wheelinsd"):
            assert line in text, f"{name} lacks {line!r}"


def test_example_config_is_valid_and_documented():
    path = SYSTEMD / "wheelinsd.toml"
    config = daemon_config.load(path)
    assert config.source.uri.startswith("serial://") and config.publish.rate_hz == 50.0
    assert not config.publish.allow_remote and config.record.dir == "/var/lib/wheelinsd/captures"
    data = tomllib.loads(path.read_text())
    assert set(data) == {"source", "publish", "record", "log", "filter", "vehicle"}
    assert config.modules == {}  # [vehicle] shows its keys; it is used with [modules.*] only


def test_units_talk_to_localhost_only_and_may_open_a_pty():
    for name in UNITS:
        assert directives(name, "IPAddressDeny") == ["any"], name
        assert directives(name, "IPAddressAllow") == ["localhost"], name
        assert "char-pts rw" in directives(name, "DeviceAllow"), name
        assert directives(name, "PrivateDevices") == ["no"], name


def test_exec_start_is_the_program_the_readme_installs():
    steps = readme_install_steps()
    venv = PROGRAM.removesuffix("/bin/wheelinsd")
    assert f"python3 -m venv {venv}" in steps and f"{venv}/bin/pip install" in steps
    for name in UNITS:
        (exec_start,) = directives(name, "ExecStart")
        assert exec_start.split()[0] == PROGRAM, name
        assert f"systemd/{name}" in steps, f"the README does not install {name}"


def test_documentation_points_at_files_the_readme_installs():
    steps = readme_install_steps()
    for name in UNITS:
        (docs,) = directives(name, "Documentation")
        for uri in docs.split():
            assert uri.startswith("file:///usr/share/doc/wheelinsd/"), uri
            page = uri.rsplit("/", 1)[1]
            assert (ROOT / "docs" / page).is_file(), page
            assert f"docs/{page}" in steps and "/usr/share/doc/wheelinsd" in steps, page


def test_ble_group_and_remote_consumers_are_documented_for_the_unit():
    text = (ROOT / "README.md").read_text()
    assert "SupplementaryGroups=dialout bluetooth" in text
    assert "IPAddressAllow=" in text and "allow_remote" in text
