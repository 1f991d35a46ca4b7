"""NEATConfig: validation naming the key, presets, TOML."""

import dataclasses

import pytest

from jaxneat.config import PAPER_OPEN_CHOICES, ConfigError, NEATConfig


def paper(**overrides):
    return NEATConfig.preset("paper", num_inputs=2, num_outputs=1, **overrides)


def test_paper_preset_holds_the_papers_settings():
    c = paper()
    assert (c.compatibility_excess_coefficient, c.compatibility_disjoint_coefficient,
            c.compatibility_weight_coefficient) == (1.0, 1.0, 0.4)
    # The paper's threshold is 3.0; the preset's 1.5 is a measured deviation, documented with its reason.
    assert c.compatibility_threshold == 1.5 and "compatibility_threshold" in PAPER_OPEN_CHOICES
    assert c.compatibility_normalize_min_genes == 20
    assert (c.weight_mutate_genome_prob, c.weight_mutate_rate, c.weight_replace_rate) == (0.8, 0.9, 0.1)
    assert (c.node_add_prob, c.conn_add_prob) == (0.03, 0.05)
    assert (c.crossover_disable_prob, c.mutate_only_prob, c.interspecies_mating_rate) == (0.75, 0.25, 0.001)
    assert c.max_stagnation == 15
    assert (c.elitism, c.elitism_min_species_size) == (1, 6)  # champion copied if the species has > 5
    assert c.activation_default == "steep_sigmoid" and c.activation_options == ("steep_sigmoid",)
    assert c.bias_node and c.pop_size == 150
    assert c.bias_init_stdev == 0 and c.bias_mutate_rate == 0 and c.response_mutate_rate == 0
    assert c.num_fixed_nodes == 4
    assert PAPER_OPEN_CHOICES  # the open choices are documented


def test_preset_overrides_and_neat_python_preset():
    assert paper(pop_size=1000).pop_size == 1000
    c = NEATConfig.preset("neat-python", num_inputs=2, num_outputs=1)
    assert (c.conn_add_prob, c.node_add_prob, c.compatibility_weight_coefficient) == (0.5, 0.2, 0.5)
    assert not c.bias_node and c.bias_mutate_rate == 0.7
    assert (c.offspring_allocation, c.mutation_order, c.speciation, c.compatibility_distance) == ("neat-python",) * 4
    assert c.node_add_split_disabled and c.node_add_zero_bias and c.node_add_new_ids
    assert c.innovation_scope == "generation" and c.crossover_tie_genes == "either"
    assert c.crossover_enabled_rule == "neat-python"
    assert c.activation_default == "neat_python_sigmoid"


@pytest.mark.parametrize("overrides, key", [
    (dict(conn_add_probb=0.1), "conn_add_probb"),
    (dict(conn_add_prob=1.5), "conn_add_prob"),
    (dict(pop_size=1), "pop_size"),
    (dict(pop_size=10.5), "pop_size"),
    (dict(bias_node="yes"), "bias_node"),
    (dict(activation_default="softsign"), "activation_default"),
    (dict(activation_options=("tanh", "nope")), "activation_options"),
    (dict(weight_min_value=5.0, weight_max_value=1.0), "weight_min_value"),
    (dict(weight_mutate_rate=0.95, weight_replace_rate=0.1), "weight_replace_rate"),
    (dict(compatibility_threshold=0.0), "compatibility_threshold"),
    (dict(survival_threshold=0.0), "survival_threshold"),
    (dict(fitness_offset="max"), "fitness_offset"),
    (dict(feed_forward=False, refine_every=5), "refine_every"),
    (dict(initial_conn_capacity=2), "initial_conn_capacity"),
    (dict(weight_mutate_power=float("nan")), "weight_mutate_power"),
    (dict(offspring_allocation="greedy"), "offspring_allocation"),
    (dict(min_species_size=3), "min_species_size"),  # only with offspring_allocation = "neat-python"
    (dict(speciation="neat-python", species_representative="champion"), "species_representative"),
    (dict(compatibility_distance="neat-python"), "compatibility_distance"),  # needs speciation = "neat-python"
    (dict(speciation="neat-python", compatibility_distance="neat-python"), "compatibility_normalize_min_genes"),
    (dict(mutation_order="structure_first"), "mutation_order"),
    (dict(innovation_scope="generation"), "crossover_tie_genes"),  # a union could hold one pair twice
    (dict(innovation_scope="species"), "innovation_scope"),
    (dict(crossover_enabled_rule="stanley"), "crossover_enabled_rule"),
    (dict(speciation="neat-python", compatibility_distance="neat-python", compatibility_normalize_min_genes=0,
          compatibility_excess_coefficient=2.0), "compatibility_excess_coefficient"),
])
def test_bad_values_raise_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=f"^{key}:"):
        paper(**overrides)


def test_unknown_preset_and_missing_keys():
    with pytest.raises(ConfigError, match="^preset:"):
        NEATConfig.preset("tensorneat", num_inputs=2, num_outputs=1)
    with pytest.raises(ConfigError, match="^num_outputs:"):
        NEATConfig.from_dict({"num_inputs": 2})
    with pytest.raises(ConfigError, match="^colour:"):
        paper().replace(colour=1)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper().pop_size = 3


def test_dict_round_trip():
    c = paper(activation_options=("tanh", "relu"), activation_default="tanh", output_activation="identity")
    assert NEATConfig.from_dict(c.to_dict()) == c


def test_from_toml(tmp_path):
    path = tmp_path / "neat.toml"
    path.write_text('preset = "paper"\nnum_inputs = 21\nnum_outputs = 9\npop_size = 500\n'
                    'activation_options = ["steep_sigmoid", "tanh"]\nactivation_mutate_rate = 0.1\n')
    c = NEATConfig.from_toml(path)
    assert (c.num_inputs, c.num_outputs, c.pop_size) == (21, 9, 500)
    assert c.activation_options == ("steep_sigmoid", "tanh") and c.compatibility_weight_coefficient == 0.4
    path.write_text("num_inputs = 2\nnum_outputs = 1\nmax_stagnatoin = 3\n")
    with pytest.raises(ConfigError, match="^max_stagnatoin:"):
        NEATConfig.from_toml(path)
