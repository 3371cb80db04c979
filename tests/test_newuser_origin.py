"""`wheelinsd origin` on a daemon whose heading reference is the start direction: the origin is
set, and the answer says that latitude/longitude stay withheld until the start heading is
stated (docs/nmea.md, "The heading reference")."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from wheelinsd.cli import main


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("heading", [None, "0"])
def test_origin_answer_says_what_a_missing_heading_withholds(tmp_path, capsys, monkeypatch,
                                                             heading):
    config = tmp_path / "w.toml"
    config.write_text("[control]\nallow_set_origin = true\n")
    port = free_udp_port()
    url = f"udp://127.0.0.1:{port}"
    daemon = subprocess.Popen(
        [sys.executable, "-m", "wheelinsd", "run", "--config", str(config), "--source",
         "sim://straight?speed=1&duration=30", "--no-record", "--publish", url,
         "--log-format", "json", *([] if heading is None else ["--heading", heading])],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert main(["listen", url, "--count", "1", "--kind", "health", "--timeout", "30"]) == 0
        capsys.readouterr()
        status = main(["origin", "52.2297,21.0122,110", url, "--timeout", "10"])
        out, err = capsys.readouterr()
        # a command that is never answered: the health messages it now also reads (at 1 Hz)
        # must not keep it waiting past --timeout
        from wheelinsd.client import Client

        with monkeypatch.context() as patch:
            patch.setattr(Client, "set_origin", lambda self, *origin: None)
            lost = main(["origin", "1,2,3", url, "--timeout", "2"])
        lost_err = capsys.readouterr().err
    finally:
        daemon.terminate()
        daemon.wait(30)
    assert status == 0, err
    assert lost == 1 and "did not answer the set_origin command in 2 s" in lost_err
    lines = out.strip().splitlines()
    assert lines[0] == "origin set: 52.229700000,21.012200000,110.000"
    if heading is None:
        assert len(lines) == 2
        assert "latitude and longitude stay withheld" in lines[1]
        assert "[filter] initial_heading_deg" in lines[1] and "--heading" in lines[1]
    else:  # a stated start heading: the origin is all the daemon lacked
        assert lines == lines[:1]


@pytest.mark.parametrize("reference, says", [
    ("configured", None),
    ("start", "no heading reference"),
    ("", "before stream schema 1.5"),
    (None, "no health message within 5 s"),
])
def test_heading_note_for_each_health_answer(reference, says):
    from wheelinsd.commands.origin import heading_note

    note = heading_note(reference, 5.0)
    if says is None:
        assert note is None
    else:
        assert note is not None and says in note and "initial_heading_deg" in note
