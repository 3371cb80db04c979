"""`wheelinsd origin LAT,LON,HEIGHT [udp://HOST:PORT]`: set a running daemon's geodetic origin.

The daemon takes it only with `[control] allow_set_origin = true`, from loopback, from a
subscriber that echoes its cookie (docs/nmea.md). Exit status 0 when it was set, 1 when the
daemon refused it or did not answer, 2 for a malformed origin.

An origin places the start point, not the frame's north: while the daemon's health says
`heading_reference` "start" (no `[filter] initial_heading_deg`, no `run --heading`), its NMEA
output and Foxglove `/fix` still withhold latitude/longitude, and the answer says so.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Iterator

from wheelinsd.bounds import Bound

TIMEOUT_S = Bound(0.1, 600.0, "seconds to wait for the daemon's answer")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `origin` subcommand."""
    p = subparsers.add_parser(
        "origin", help="set a running daemon's geodetic origin (its [control] must allow it)",
        description="Send a set_origin command to a running daemon on this host and print its "
        "answer. The daemon's config must have [control] allow_set_origin = true.")
    p.add_argument("origin", metavar="LAT,LON,HEIGHT",
                   help="degrees, degrees, metres above the WGS84 ellipsoid")
    p.add_argument("url", nargs="?", default=None,
                   help="the daemon's publish address (default udp://127.0.0.1:29470)")
    p.add_argument("--timeout", type=TIMEOUT_S.arg(), default=5.0, metavar="S",
                   help="exit 1 if the daemon does not answer within S seconds (default 5)")
    p.set_defaults(func=run)


WITHHELD = "latitude and longitude stay withheld (NMEA output, Foxglove /fix)"


def heading_note(reference: str | None, timeout_s: float) -> str | None:
    """What an origin set on a daemon with this health `heading_reference` does not yet give
    (None: nothing to add). ``reference`` None: no health message came within ``timeout_s``;
    ``""``: a daemon older than the key (schema 1.5) does not say."""
    from wheelinsd.outputs.sink import HEADING_ADVICE, NO_HEADING
    from wheelinsd.schema.status import HeadingReference

    if reference == HeadingReference.CONFIGURED:
        return None
    if reference == HeadingReference.START:
        return f"but {WITHHELD}: {NO_HEADING} (or run --heading DEG; docs/nmea.md)"
    why = (f"no health message within {timeout_s:g} s" if reference is None
           else "the daemon's health does not say (a daemon before stream schema 1.5)")
    return (f"heading reference not known ({why}): unless the daemon's configuration states "
            f"one, {WITHHELD} ({HEADING_ADVICE}, or run --heading DEG; docs/nmea.md)")


def run(args: argparse.Namespace) -> int:
    from wheelinsd.client import Client, SubscriptionRefused
    from wheelinsd.geodesy import Origin
    from wheelinsd.outputs import stream

    origin = Origin.parse(args.origin, "origin")
    url = args.url or "udp://127.0.0.1:29470"
    reference: str | None = None
    deadline = time.monotonic() + args.timeout  # health messages must not keep it waiting
    try:
        with Client(url, kinds=["origin", "health"], timeout_s=args.timeout) as client:
            client.set_origin(*dataclasses.astuple(origin))
            messages = iter(client)
            for message in messages:
                if message["kind"] == "origin":
                    break
                reference = str(message.get("heading_reference", ""))
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{url} did not answer the set_origin command in "
                                       f"{args.timeout:g} s (its health messages arrive)")
            result = str(message["result"])
            if result == "set":
                print(f"origin set: {Origin(*message['origin']).describe()}", flush=True)
                if reference is None:  # the next health message says what north is
                    reference = _next_reference(messages)
    except (TimeoutError, SubscriptionRefused) as exc:
        print(f"wheelinsd origin: {exc}", file=sys.stderr)
        return 1
    if result != "set":
        print(f"wheelinsd origin: refused: {result} ({stream.ORIGIN_RESULTS.get(result, '?')})",
              file=sys.stderr)
        return 1
    note = heading_note(reference, args.timeout)
    if note:
        print(note)
    return 0


def _next_reference(messages: Iterator[dict]) -> str | None:
    """The `heading_reference` of the next health message (None: none before the timeout)."""
    try:
        for message in messages:
            if message["kind"] == "health":
                return str(message.get("heading_reference", ""))
    except TimeoutError:
        pass
    return None
