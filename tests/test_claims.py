"""experiments.claims: the "claims" config schema (errors with dotted paths), subsets, report."""

import pathlib

import numpy as np
import pytest

from experiments import claims
from experiments.config import parse, parse_text
from experiments.schema import ConfigError

CONFIG = pathlib.Path(__file__).resolve().parent.parent / "experiments" / "configs" / "claims.toml"


def test_shipped_config_parses_and_reaches_down_to_ten_samples():
    config = parse_text(CONFIG.read_text())
    assert isinstance(config, claims.ClaimsConfig)
    assert config.data.sizes[0] == 10 and config.data.seeds >= 10
    assert set(config.data.sets) == set(claims.CLAIM_SETS)
    assert set(config.refinement.modes) == set(claims.MODES)


@pytest.mark.parametrize("data, message", [
    ({"data": {"sets": ["position_angel"]}}, "data.sets.0: must be one of"),
    ({"data": {"sizes": [100, 10]}}, "data.sizes: must be increasing"),
    ({"data": {"seeds": 1}}, "data.seeds: must be >= 2"),
    ({"mlp": {"hidden": ["32xx"]}}, "mlp.hidden.0"),
    ({"mlp": {"validation_fraction": 0.0}}, "mlp.validation_fraction"),
    ({"neat": {"position_angle": {"pop_sise": 3}}}, "neat.position_angle.pop_sise: unknown key"),
    ({"neat": {"angle_activation": {"weight_mutate_rate": 2.0}}}, "neat.angle_activation.weight_mutate_rate"),
    ({"refinement": {"modes": ["lamarck"]}}, "refinement.modes.0"),
    ({"refinement": {"refine_steps": 0}}, "refinement.refine_steps"),
    ({"refinement": {"enabled": False}}, "reach.enabled"),
])
def test_bad_keys_are_named(data, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        parse({"experiment": "claims", **data})


def test_refinement_modes_become_neat_keys():
    r = claims.RefinementStudyConfig()
    assert r.refine_keys("plain") == {}
    keys = r.refine_keys("baldwinian")
    config = claims.ClaimsNEATConfig().config("position_angle", 9, 3, "neat", **keys)
    assert config.refine_mode == "baldwinian" and config.refine_every == r.refine_every
    assert config.pop_size == claims.ClaimsNEATConfig().pop_size


def test_subsets_are_distinct_rows_and_differ_between_seeds():
    idx = claims.subsets(50, 10, 4)
    assert idx.shape == (4, 10)
    assert all(len(set(row)) == 10 and row.max() < 50 for row in idx)
    assert len({tuple(row) for row in idx}) == 4
    np.testing.assert_array_equal(idx, claims.subsets(50, 10, 4))


def test_markdown_lists_every_row():
    entry = lambda mean: {"mean": mean, "ci95": 0.01, "n": 3, "nonfinite": 0, "std": 0.01}
    row = lambda method, n: {"method": method, "n": n, "parameters": 12, "train_fitness": entry(0.8),
                             "test_fitness": entry(0.7), "wall_s_per_seed": 1.0}
    metrics = {"claims": {"position_angle": {"pool": 100, "test": 20, "inputs": 9, "outputs": 3,
                                             "rows": [row("NEAT", 10), row("MLP 8", 10), row("NEAT", 100)]}}}
    text = claims.markdown(metrics)
    assert text.count("| NEAT |") == 2 and "| 10 | MLP 8 | 12 | 0.800 ± 0.010 | 0.700 ± 0.010 | 1.00 |" in text
