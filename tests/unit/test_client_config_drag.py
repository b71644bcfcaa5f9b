"""configs/client.yaml's drag_vertical_ratio: loaded, checked, and handed to the pipeline's drag filter."""

from __future__ import annotations

import math

import pytest

from offboard.client_config import load_client_config, parse_client_config
from offboard.config import ConfigError, config_dir, read_yaml


def _doc() -> dict:
    return dict(read_yaml(config_dir() / "client.yaml"))


def test_the_bundled_configuration_models_sihs_isotropic_drag():
    assert load_client_config().drag_vertical_ratio == 1.0


@pytest.mark.parametrize("bad", [-0.1, 2.5, math.nan])
def test_a_ratio_out_of_range_is_refused_naming_the_key(bad):
    doc = _doc()
    doc["drag_vertical_ratio"] = bad
    with pytest.raises(ConfigError, match="drag_vertical_ratio"):
        parse_client_config(doc, "client.yaml")


def test_the_key_is_required():
    doc = _doc()
    del doc["drag_vertical_ratio"]
    with pytest.raises(ConfigError, match="drag_vertical_ratio"):
        parse_client_config(doc, "client.yaml")
