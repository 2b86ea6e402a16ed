"""A job's Hydra record, written with libyaml, is the text OmegaConf's own YAML gives."""

from __future__ import annotations

from omegaconf import OmegaConf

from pipeline.callbacks import _save_config


def test_the_record_is_omegaconfs_yaml_to_the_byte(tmp_path):
    # strings that read as numbers or booleans keep their quotes, interpolations stay as
    # written, and long, multi-line and non-ASCII strings come out as OmegaConf writes them
    cfg = OmegaConf.create({
        "numbers_as_text": ["1e-3", "10", "0x1f", ".5", "inf", "1_000"], "booleans_as_text": ["true", "No", "off"],
        "values": {"int": 3, "float": 1e-3, "bool": False, "none": None, "empty": "", "list": [[1, 2], {"a": "b"}]},
        "interpolation": "${values.int}", "env": "${oc.env:HOME,/tmp}", "unicode": "r\u00e9f\u00e9rence \u00b5m",
        "long": "x " * 60, "lines": "first\nsecond\n", "colon": "key: value", "hash": "a # b", "star": "*anchor",
        "override": "algo=pso", "sweep": "range(25,4,-5)", "path": "outputs/${name}/${hydra.job.override_dirname}",
    })
    _save_config(OmegaConf.to_container(cfg, resolve=False, enum_to_str=True), "config.yaml", tmp_path / ".hydra")
    assert (tmp_path / ".hydra" / "config.yaml").read_text(encoding="utf-8") == OmegaConf.to_yaml(cfg)
