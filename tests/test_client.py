"""Publisher and client over real UDP sockets: subscribe, keepalive, leave, refuse, drop."""

import asyncio
import socket
import threading

import msgpack
import pytest
from stream_helpers import health, until

from wheelinsd.client import Client
from wheelinsd.errors import UserError
from wheelinsd.outputs import stream
from wheelinsd.outputs.stream import parse_udp_url
from wheelinsd.outputs.udp import Publisher, is_loopback


def control(kind, sock, address):
    sock.sendto(stream.encode(stream.control_message(kind)), address)


def test_parse_udp_url():
    assert parse_udp_url("udp://127.0.0.1:5000") == ("127.0.0.1", 5000)
    assert parse_udp_url("udp://[::1]:7") == ("::1", 7)
    for bad, named in (("tcp://h:1", "udp://"), ("udp://h:99999", "port"),
                       ("udp://h:1/x", "nothing else")):
        with pytest.raises(UserError, match=named):
            parse_udp_url(bad)


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("127.5.0.1") and is_loopback("::1")
    assert is_loopback("::ffff:127.0.0.1")
    assert not is_loopback("192.168.1.2") and not is_loopback("localhost-ish")


def test_two_async_clients_receive_then_one_leaves():
    async def main():
        pub = Publisher("127.0.0.1", 0)
        pub.start()
        url = "udp://{}:{}".format(*pub.address)
        a, b = Client(url), Client(url)
        got = {"a": [], "b": []}

        async def read(name, client, n):
            async for message in client.aiter():
                got[name].append(message["seq"])
                if len(got[name]) >= n:
                    return

        ta = asyncio.create_task(read("a", a, 5))
        tb = asyncio.create_task(read("b", b, 10))
        await until(lambda: len(pub.subscribers) == 2)
        seq = 0
        while not (ta.done() and tb.done()):
            pub.publish(health(seq))
            seq += 1
            await asyncio.sleep(0.005)
            if ta.done() and a._sock.fileno() >= 0:
                a.close()
                await until(lambda: len(pub.subscribers) == 1)
        b.close()
        await until(lambda: not pub.subscribers)
        pub.close()
        return got

    got = asyncio.run(main())
    assert len(got["a"]) == 5 and len(got["b"]) == 10
    assert got["b"] == sorted(got["b"])


def test_blocking_client_iterates_and_times_out():
    async def main():
        pub = Publisher("127.0.0.1", 0)
        pub.start()
        received = []
        errors = []

        def reader():
            client = Client("udp://{}:{}".format(*pub.address), timeout_s=0.5)
            try:
                for message in client:
                    received.append(message)
            except TimeoutError as exc:
                errors.append(exc)
            finally:
                client.close()

        thread = threading.Thread(target=reader)
        thread.start()
        await until(lambda: pub.subscribers)
        for seq in range(3):
            pub.publish(health(seq))
            await asyncio.sleep(0.01)
        await until(lambda: not thread.is_alive(), timeout=3.0)
        pub.close()
        return received, errors

    received, errors = asyncio.run(main())
    assert [m["seq"] for m in received] == [0, 1, 2]
    assert len(errors) == 1 and "in 0.5 s" in str(errors[0])


def test_keepalive_timeout_drops_a_silent_consumer():
    async def main():
        pub = Publisher("127.0.0.1", 0, timeout_s=0.2)
        pub.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        control("subscribe", sock, pub.address)
        await until(lambda: pub.subscribers)
        await asyncio.sleep(0.8)
        pub.publish(health())
        left = dict(pub.subscribers)
        sock.close()
        pub.close()
        return left

    assert asyncio.run(main()) == {}


def test_vanished_consumer_is_dropped_on_port_unreachable():
    async def main():
        pub = Publisher("127.0.0.1", 0)
        pub.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        control("subscribe", sock, pub.address)
        await until(lambda: pub.subscribers)
        sock.close()
        for seq in range(20):
            pub.publish(health(seq))
            await asyncio.sleep(0.01)
            if not pub.subscribers:
                break
        state = (dict(pub.subscribers), pub.unreachable)
        pub.close()
        return state

    subscribers, unreachable = asyncio.run(main())
    assert subscribers == {} and unreachable == 1


def test_non_control_and_oversized_datagrams_are_ignored_and_counted():
    async def main():
        pub = Publisher("127.0.0.1", 0)
        pub.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        command = {"schema": list(stream.SCHEMA), "kind": "command", "code": "stop_streaming"}
        sock.sendto(msgpack.packb(command), pub.address)
        sock.sendto(b"\x00" * 1000, pub.address)
        sock.sendto(b"not msgpack \xc1", pub.address)
        await until(lambda: pub.bad_control == 3)
        state = (dict(pub.subscribers), pub.describe())
        sock.close()
        pub.close()
        return state

    subscribers, described = asyncio.run(main())
    assert subscribers == {} and described["bad_control"] == 3


def test_remote_subscriber_refused_unless_allowed():
    pub = Publisher("127.0.0.1", 0)
    data = stream.control_datagram("subscribe")
    pub._control(data, ("192.0.2.10", 4000))
    assert pub.subscribers == {} and pub.describe()["refused_remote"] == 1
    open_pub = Publisher("127.0.0.1", 0, allow_remote=True)
    cookie = stream.decode(open_pub._control(data, ("192.0.2.10", 4000)))["cookie"]
    open_pub._control(stream.control_datagram("subscribe", cookie), ("192.0.2.10", 4000))
    assert list(open_pub.subscribers) == [("192.0.2.10", 4000)]


def test_consumer_that_never_reads_does_not_hold_back_others():
    async def main():
        pub = Publisher("127.0.0.1", 0)
        pub.start()
        lazy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        lazy.bind(("127.0.0.1", 0))
        control("subscribe", lazy, pub.address)
        client = Client("udp://{}:{}".format(*pub.address))
        seqs = []

        async def read():
            async for message in client.aiter():
                seqs.append(message["seq"])
                if len(seqs) == 300:
                    return

        task = asyncio.create_task(read())
        await until(lambda: len(pub.subscribers) == 2)
        seq = 0
        while not task.done():
            pub.publish(health(seq))
            seq += 1
            if seq % 10 == 0:
                await asyncio.sleep(0.001)
        client.close()
        lazy.close()
        pub.close()
        return seqs

    seqs = asyncio.run(main())
    assert len(seqs) == 300


def test_bind_conflict_is_a_user_error():
    async def main():
        first = Publisher("127.0.0.1", 0)
        first.start()
        second = Publisher("127.0.0.1", first.address[1])
        try:
            with pytest.raises(UserError, match="publish address"):
                second.start()
        finally:
            first.close()

    asyncio.run(main())


def test_the_client_imports_neither_numpy_nor_the_filter():
    """What README promises a consumer: `wheelinsd.client` needs the standard library, msgpack
    and msgspec (the stream schema), not numpy, structlog or the filter core."""
    import subprocess
    import sys

    code = ("import sys, wheelinsd.client; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'structlog', 'pymap3d') or m.startswith('wheelinsd.core')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[]", out.stdout
