"""`wheelinsd listen [udp://HOST:PORT] [--count N] [--json]`: print the daemon's stream."""

from __future__ import annotations

import argparse
import json
import sys

from wheelinsd.bounds import Bound

COUNT = Bound(1, 2**63 - 1, "messages to print before exiting", integer=True)
NOTICE_S = 3.0
"""Without --timeout: after this long with no message, say so once on stderr and keep waiting
(a daemon answers a subscribe at once; a silent terminal looks like a hang)."""
TIMEOUT_S = Bound(0.01, 86400.0, "seconds without a message: below 10 ms no daemon keeps up; "
                  "beyond a day, run without --timeout")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `listen` subcommand."""
    p = subparsers.add_parser("listen", help="subscribe to a running daemon and print its stream",
                              description="Subscribe to a daemon's pose stream and print each "
                              "message (one JSON object per line with --json).")
    p.add_argument("url", nargs="?", default=None,
                   help="the daemon's publish address (default udp://127.0.0.1:29470)")
    p.add_argument("--count", type=COUNT.arg(), default=None, metavar="N",
                   help="exit 0 after N messages")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--kind", action="append", choices=("pose", "health"), default=None,
                   help="only this kind (repeatable; default all)")
    p.add_argument("--timeout", type=TIMEOUT_S.arg(), default=None, metavar="S",
                   help="exit 1 if no message arrives for S seconds")
    p.set_defaults(func=run)


def format_message(message: dict) -> str:
    """One readable line for a person at a terminal."""
    if message.get("kind") == "pose":
        n, e, d = message["pos_ned_m"]
        return (f"pose  #{message['seq']:<7d} t={message['t_dev_s']:9.3f}s  "
                f"N={n:9.3f} E={e:9.3f} D={d:7.3f} m  hdg={message['heading_deg']:7.2f} deg  "
                f"v={message['speed_mps']:5.2f} m/s  dist={message['distance_m']:8.2f} m  "
                f"[{message['status']}, {message['model']}]")
    if message.get("kind") == "health":
        source = message.get("source", {})
        return (f"health #{message['seq']:<6d} source={source.get('state')} "
                f"rate={message['packet_rate_hz']:.1f}/{message['nominal_rate_hz']:.1f} Hz "
                f"crc={message['crc_errors']} skipped={message['bytes_skipped']} "
                f"gaps={message['seq_gaps']} sat={message['saturations']} "
                f"rejected={message['rejected_updates']} filter={message['filter_status']}")
    return json.dumps(message, default=str)


def run(args: argparse.Namespace) -> int:
    """Print messages until --count is reached, --timeout passes, or the output closes."""
    from wheelinsd.client import Client, SubscriptionRefused
    from wheelinsd.outputs.stream import DEFAULT_HOST, DEFAULT_PORT, to_json_safe

    url = args.url or f"udp://{DEFAULT_HOST}:{DEFAULT_PORT}"
    printed = 0
    notice = args.timeout is None
    with Client(url, kinds=args.kind, timeout_s=NOTICE_S if notice else args.timeout) as client:
        while True:
            try:
                for message in client:
                    if args.json:
                        line = json.dumps(to_json_safe(message), separators=(",", ":"))
                    else:
                        line = format_message(message)
                    sys.stdout.write(line + "\n")
                    sys.stdout.flush()
                    printed += 1
                    if args.count is not None and printed >= args.count:
                        return 0
            except TimeoutError as exc:
                if not notice:
                    print(f"wheelinsd listen: {exc}", file=sys.stderr)
                    return 1
                print(f"wheelinsd listen: {exc}; still waiting (Ctrl-C to stop, --timeout S "
                      "to give up)", file=sys.stderr, flush=True)
                notice, client.timeout_s = False, None
            except SubscriptionRefused as exc:
                print(f"wheelinsd listen: {exc}", file=sys.stderr)
                return 1
