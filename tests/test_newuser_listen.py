"""`wheelinsd listen` with no daemon at the address and no --timeout: it says so once on stderr
and keeps waiting (a silent terminal looks like a hang), instead of printing nothing forever."""

from __future__ import annotations

import select
import socket
import subprocess
import sys


def test_listen_says_once_that_nothing_answers_and_keeps_waiting():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nobody publishes here once it is closed
    listen = subprocess.Popen([sys.executable, "-m", "wheelinsd", "listen",
                               f"udp://127.0.0.1:{port}"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert listen.stderr is not None
        ready, _, _ = select.select([listen.stderr], [], [], 30.0)
        assert ready, "no notice on stderr within 30 s"
        line = listen.stderr.readline()
        assert listen.poll() is None, "listen must keep waiting after the notice"
    finally:
        listen.terminate()
        out, rest = listen.communicate(timeout=30)
    assert line.startswith(f"wheelinsd listen: no message from udp://127.0.0.1:{port} in 3 s")
    assert "is a daemon publishing at this address?" in line and "still waiting" in line
    assert out == "" and "no message" not in rest  # said once
