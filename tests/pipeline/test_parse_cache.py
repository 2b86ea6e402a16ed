"""OmegaConf's parse trees kept per string (``pipeline.parse_cache``): the same resolutions."""

from __future__ import annotations

import omegaconf.base
import omegaconf.grammar_parser
import pytest
from omegaconf import OmegaConf
from omegaconf.errors import GrammarParseError

import pipeline  # noqa: F401 - importing the package keeps the trees
from pipeline.parse_cache import remember_parse_trees

TEMPLATE = "${controller.name}_${algo.name}-i${particles}_F${disturbance}_s${seed}"


def test_the_package_keeps_the_trees_once():
    kept = omegaconf.base.parse
    remember_parse_trees()
    assert omegaconf.base.parse is kept and kept.__wrapped__ is omegaconf.grammar_parser.parse


def test_a_kept_tree_resolves_each_config_to_its_own_values(monkeypatch):
    kept = omegaconf.base.parse
    kept.cache_clear()
    configs = [OmegaConf.create({"controller": {"name": c}, "algo": {"name": a}, "particles": p,
                                 "disturbance": f, "seed": s, "dir": TEMPLATE, "log": "${dir}/job.log",
                                 "nested": "${oc.env:EHA_TEST_UNSET,${seed}}", "plain": 3})
               for c, a, p, f, s in [("msmc", "pso", 25, 10500.0, 0), ("csmc", "gsa", 5, 2e4, 9)]]
    # OmegaConf's own parser, for each string and config afresh
    monkeypatch.setattr(omegaconf.base, "parse", omegaconf.grammar_parser.parse)
    expected = [OmegaConf.to_container(c, resolve=True) for c in configs]
    monkeypatch.setattr(omegaconf.base, "parse", kept)
    assert expected[0]["log"] == "msmc_pso-i25_F10500.0_s0/job.log" and expected[1]["nested"] == "9"
    for _ in range(2):
        got = [OmegaConf.to_container(c, resolve=True) for c in configs]
        assert got == expected
    info = kept.cache_info()
    assert info.hits >= 3 * 3 and info.currsize == 3  # dir, log, nested: parsed once each


def test_a_string_that_does_not_parse_raises_every_time():
    omegaconf.base.parse.cache_clear()
    for _ in range(2):
        with pytest.raises(GrammarParseError):
            omegaconf.base.parse("${a.b")
        with pytest.raises(GrammarParseError):
            OmegaConf.create({"bad": "${a.b"})
    assert omegaconf.base.parse.cache_info().currsize == 0
