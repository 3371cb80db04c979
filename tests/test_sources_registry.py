"""The source registry: a new source is one file plus one registry line, through `register` or
an entry point; its parameters are checked, its help and errors generated from its class."""

from __future__ import annotations

import asyncio
import importlib.metadata
from importlib.metadata import EntryPoint

import pytest
from toy_source import ToySource

from wheelinsd.cli import main
from wheelinsd.daemon.config import DaemonConfig
from wheelinsd.daemon.pipeline import Pipeline
from wheelinsd.errors import UserError
from wheelinsd.sources import open_source, registry
from wheelinsd.sources.uri import parse_source_uri


@pytest.fixture
def toy():
    """The toy registered for one test, and the registry as it was afterwards."""
    before = registry.sources()
    registry.register(ToySource)  # the one registry line
    yield ToySource
    registry._classes.clear()
    registry._classes.update(before)


def test_the_daemon_reads_from_a_registered_toy_source(toy):
    pipeline = Pipeline(DaemonConfig().with_overrides({
        "source.uri": "toy://straight?seconds=2&batch=5", "publish.address": "udp://127.0.0.1:0"}))
    assert isinstance(pipeline.source, ToySource) and pipeline.source.batch == 5
    assert asyncio.run(pipeline.run()) == 0
    from wheelinsd.sim import simulate

    assert pipeline.samples == len(simulate("straight", seed=1, duration=2.0).t_s)  # every one
    assert pipeline.last_health["source"]["kind"] == "toy"


def test_a_toy_source_parameters_are_checked_and_named(toy, capsys):
    with pytest.raises(UserError, match=r"parameter seconds=100\.0: 100\.0 is out of range"):
        parse_source_uri("toy://straight?seconds=100")
    with pytest.raises(UserError, match="unknown parameter 'speed' for toy; allowed: batch, "
                       "seconds"):
        parse_source_uri("toy://straight?speed=1")
    with pytest.raises(UserError, match="missing the scenario name"):
        parse_source_uri("toy://")
    with pytest.raises(UserError, match="toy://nowhere: unknown scenario"):
        open_source("toy://nowhere")
    assert parse_source_uri("toy://loops").finite
    assert main(["run", "--source", "toy://straight?batch=0"]) == 2
    assert "parameter batch=0" in capsys.readouterr().err
    assert main(["run", "--help"]) == 0
    help_text = capsys.readouterr().out
    assert "toy://SCENARIO?seconds=3" in help_text
    assert "seconds: seconds simulated; a number in 0.5..60 (default 3.0)" in help_text


def test_an_unknown_scheme_lists_every_registered_one(toy):
    with pytest.raises(UserError, match="expected one of serial, ble, replay, sim, simpair, toy"):
        parse_source_uri("can://vcan0")


def test_an_entry_point_adds_a_source(monkeypatch):
    ep = EntryPoint(name="toy", value="toy_source:ToySource", group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(importlib.metadata, "entry_points",
                        lambda group: [ep] if group == registry.ENTRY_POINT_GROUP else [])
    monkeypatch.setattr(registry, "_loaded", False)
    monkeypatch.setattr(registry, "_classes", {})
    assert registry.schemes() == ("serial", "ble", "replay", "sim", "simpair", "toy")
    assert parse_source_uri("toy://loops?seconds=1").options == ToySource.Params(seconds=1.0)
