"""`wheelinsd run`: the daemon (source -> filter core -> UDP pose stream, recording captures).

Flags override the TOML config. A bad config, URI or address is refused before anything starts
(exit status 2, one line naming the key). Finite sources (replay, sim) end with exit status 0
after flushing; live sources run until SIGTERM, which also exits 0 after flushing.
"""

from __future__ import annotations

import argparse


class _SourcesHelp(argparse._HelpAction):
    """``-h``: the help, with the source URIs from the source registry (imported only now, so
    building the parser loads no source)."""

    def __call__(self, parser: argparse.ArgumentParser, *args: object, **kwargs: object) -> None:
        from wheelinsd.sources import registry

        parser.description = f"{parser.description}\n\n{registry.help_text()}"
        super().__call__(parser, *args, **kwargs)  # type: ignore[arg-type]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `run` subcommand; its source help comes from the source registry."""
    p = subparsers.add_parser(
        "run", help="run the daemon: read the IMU, navigate, publish the pose stream",
        description="Run the dead-reckoning daemon.", add_help=False,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-h", "--help", action=_SourcesHelp, help="show this help message and exit")
    p.add_argument("--config", metavar="FILE", help="TOML config (see systemd/wheelinsd.toml)")
    p.add_argument("--source", metavar="URI", help="source URI (overrides source.uri)")
    p.add_argument("--publish", metavar="udp://HOST:PORT",
                   help="publish address (overrides publish.address)")
    p.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                   help="serve the Foxglove live view (default 127.0.0.1:8765; open "
                   "ws://127.0.0.1:8765 in Foxglove) (foxglove.address)")
    p.add_argument("--rate", type=float, metavar="HZ", help="pose rate (overrides publish.rate_hz)")
    p.add_argument("--record", metavar="DIR", help="capture directory (overrides record.dir)")
    p.add_argument("--no-record", action="store_true", help="do not record captures")
    p.add_argument("--model", metavar="M",
                   help="measurement model: velocity, displacement or contact (filter.model)")
    p.add_argument("--nmea", metavar="URI",
                   help="also send NMEA 0183 (GGA, RMC, VTG, HDT, GST; needs an origin): "
                   "udp://HOST:PORT, tcp://HOST:PORT (listen) or pty://PATH (nmea.uri)")
    p.add_argument("--origin", metavar="LAT,LON,HEIGHT",
                   help="geodetic origin of the start point: degrees, degrees, metres above the"
                   " WGS84 ellipsoid (the [origin] table)")
    p.add_argument("--heading", type=float, metavar="DEG",
                   help="vehicle heading at the start, degrees clockwise from true north; "
                   "without it north is the start direction and nothing is sent as latitude/"
                   "longitude (filter.initial_heading_deg)")
    p.add_argument("--log-format", choices=("auto", "json", "console"), default=None,
                   help="log lines: JSON, console, or auto (JSON unless a terminal) (log.format)")
    p.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default=None,
                   help="least severe level logged (log.level)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load and check the configuration, then run the pipeline until it ends."""
    import asyncio

    from wheelinsd.daemon import config as daemon_config
    from wheelinsd.daemon import logs as daemon_logging
    from wheelinsd.daemon.pipeline import Pipeline
    from wheelinsd.errors import ConfigError
    from wheelinsd.geodesy import Origin

    config = (daemon_config.load(args.config) if args.config
              else daemon_config.DaemonConfig())
    origin = Origin.parse(args.origin) if args.origin else None
    config = config.with_overrides({
        "source.uri": args.source, "publish.address": args.publish, "publish.rate_hz": args.rate,
        "record.dir": "" if args.no_record else args.record, "log.level": args.log_level,
        "log.format": args.log_format, "filter.model": args.model or None,
        "foxglove.address": args.foxglove or None, "nmea.uri": args.nmea or None,
        "filter.initial_heading_deg": args.heading,
        "origin.lat_deg": origin.lat_deg if origin else None,
        "origin.lon_deg": origin.lon_deg if origin else None,
        "origin.height_m": origin.height_m if origin else None})
    if args.heading is not None:  # the flag overrides the file: a wheel's own value too
        own = config.heading_modules()
        if own:
            raise ConfigError(f"modules.{own[0]}.initial_heading_deg", "--heading sets the "
                              "start heading of both wheels ([filter]); remove this one")
    fmt = config.log.format
    daemon_logging.configure(config.log.level, json_lines=None if fmt == "auto" else fmt == "json")

    async def main() -> int:
        if config.modules:  # a vehicle with two wheel modules (docs/daemon.md, Two modules)
            from wheelinsd.daemon.vehicle import VehiclePipeline

            return await VehiclePipeline(config).run()
        pipeline = Pipeline(config)
        return await pipeline.run()

    try:
        return asyncio.run(main())
    finally:
        daemon_logging.flush()
