"""Sweeps without a fleet: the ``--vary`` syntax and the varied parameters' checks
(bitshox_ti.commands.sweep.params), and ``sweep()``'s keywords, which are SweepOptions'."""

import dataclasses
import inspect

import pytest

import bitshox_ti as bs
from bitshox_ti.commands.sweep import SweepOptions, make_params, parse_vary

RALLY = bs.CarSpec.preset("rally")


def test_vary_parsing_and_shorthands():
    assert parse_vary("spring_front=2e4:8e4") == ("spring_front", (20000.0, 80000.0))
    assert parse_vary("drive=fwd, awd") == ("drive", ["fwd", "awd"])
    assert parse_vary("friction=0.8,1.0,1.2") == ("friction", [0.8, 1.0, 1.2])
    (p,) = make_params(RALLY, {"damper": (1000.0, 5000.0)})
    assert p.fields == ("damper_front", "damper_rear")
    # A range whose end needs another varied field is accepted (its bad combinations become rows).
    make_params(RALLY, {"rest_length_front": (0.1, 0.4), "travel_front": (0.05, 0.2)})
    with pytest.raises(ValueError, match=r"refuses rest_length_front=0.1: travel_front=0.22"):
        make_params(RALLY, {"rest_length_front": (0.1, 0.4)})


def test_sweep_keywords_are_the_options_with_the_same_defaults():
    keywords = {name: p.default for name, p in inspect.signature(bs.sweep).parameters.items()
                if p.kind is inspect.Parameter.KEYWORD_ONLY}
    options = {f.name: f.default for f in dataclasses.fields(SweepOptions)}
    assert keywords.pop("_crash_worker") is None and options.pop("crash_worker") is None
    assert keywords == options
