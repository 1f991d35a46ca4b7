"""Seeds as an axis of a reach experiment (experiments.seeds): one complete run per seed, interrupted and
resumed across the seeds, the statistics over seeds, and `reach` on every seed with a pooled view."""

import json
import pathlib

import jax
import numpy as np
import pytest

from experiments import config as experiment_config
from experiments import reach_experiment, runfolder, schema
from experiments import runner, seeds, stats, training
from jaxneat import load_genome
from jaxneat.genome import next_pow2

SMOKE = pathlib.Path(__file__).resolve().parent.parent / "experiments" / "configs" / "smoke.toml"


def prepare(folder, text, resume=False):
    config = experiment_config.resolve(text, assignments=["figures.enabled=false", "seeds=[0, 1]"])
    runfolder.prepare(folder, config, config_name="smoke", source=str(SMOKE), source_text=text, resume=resume)
    return config


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """The smoke config with seeds 0 and 1, stopped in seed 1's first training stage and resumed."""
    folder = tmp_path_factory.mktemp("seeds")
    text = SMOKE.read_text()
    prepare(folder, text)
    with pytest.raises(runfolder.Interrupted):
        runner.run(folder, echo=lambda line: None, stop_after_generations=9)  # seed 0 has 7 generations
    lines = []
    prepare(folder, text, resume=True)
    metrics = runner.run(folder, echo=lines.append)
    return folder, metrics, lines


def test_every_seed_is_a_complete_run_and_the_resume_skips_finished_seeds(two_seeds):
    folder, metrics, lines = two_seeds
    assert "seed 0: complete before, skipped (seeds/seed0)" in lines
    assert any(line.startswith("[seed 1] [position_angle 0_regression] resumed from") for line in lines)
    for seed in (0, 1):
        sub = runfolder.read_json(seeds.seed_folder(folder, seed) / "metrics.json")
        assert sub["complete"] and sub["seed"] == seed
        assert runner.config_as_run(seeds.seed_folder(folder, seed)).seeds == ()
    assert metrics["complete"] and metrics["seeds"] == [0, 1]
    genomes = [json.loads((seeds.seed_folder(folder, s) / "controllers" / "position_angle.genome.json").read_text())
               for s in (0, 1)]
    assert genomes[0]["connections"] != genomes[1]["connections"]  # other seeds, other networks


def test_every_seed_evaluates_its_nets_in_the_configs_shapes_and_trains_on_its_own_pa_size(two_seeds):
    folder, _, _ = two_seeds
    config = reach_experiment.config_of(seeds.seed_folder(folder, 0))
    p = training.arm_params(config)
    shapes = []
    for seed in (0, 1):
        sub = seeds.seed_folder(folder, seed)
        stages = [pa for pair in reach_experiment.evaluation_pairs(sub, config, p, [("neat_pa", "neat_aa_working")])
                  for pa in pair]
        shapes.append([jax.tree.map(np.shape, stage.params) for stage in stages])
        for source in ("neat_pa", "neat_aa_working"):
            name = reach_experiment.SOURCE_CONTROLLERS[source]
            neat_config = getattr(config.controllers, name).neat_config(f"controllers.{name}")
            net = reach_experiment.policy(sub, config, p, source).params[0]
            assert net.conn_weight.shape == (neat_config.conn_capacity,)
            assert net.node_bias.shape == (neat_config.node_capacity,)
        genome = load_genome(sub / "controllers" / "position_angle.genome.json")
        own = reach_experiment.policy(sub, config, p, "neat_pa", own_size=True).params[0]
        assert own.conn_weight.shape == (next_pow2(genome.num_connections),)
    assert shapes[0] == shapes[1]  # one compiled evaluation for both seeds


def test_the_statistics_over_seeds_are_the_t_intervals_of_the_seed_rows(two_seeds):
    folder, metrics, _ = two_seeds
    over = metrics["reach_over_seeds"]
    assert set(over) == {"reference", "neat_pa+neat_aa_working"}
    for combination, entry in over.items():
        for key in ("success_rate", "median_error_m", "p95_error_m"):
            values = [row["reach"][combination][key] for row in metrics["per_seed"]]
            assert entry[key]["values"] == values
            expected = stats.mean_ci(values)
            assert entry[key]["mean"] == pytest.approx(float(expected["mean"]))
            assert entry[key]["ci"] == pytest.approx(float(expected["ci"]))
            assert entry[key]["n"] == 2
    # The reference controller has no NEAT part: every seed reaches exactly alike.
    assert over["reference"]["median_error_m"]["ci"] == 0.0
    table = (folder / seeds.TABLE).read_text()
    assert table.splitlines()[0] == ("| combination | held % | median mm | p95 mm | held % seed 0 | held % seed 1 |")
    assert table.rstrip() in runfolder.summary(folder)  # `show` prints it


def test_reach_on_a_multi_seed_run_reports_every_seed_and_the_pool(two_seeds):
    folder, _, _ = two_seeds
    targets = np.array([[0.05, 0.45], [0.1, 0.4]])
    result = seeds.reach_targets(folder, targets)
    assert [entry["seed"] for entry in result["per_seed"]] == [0, 1]
    assert result["summary"]["n"] == 4 and result["summary"]["n_unreachable"] == 0 and len(result["targets"]) == 4
    assert [row["seed"] for row in result["targets"]] == [0, 0, 1, 1]
    alone = reach_experiment.reach_targets(seeds.seed_folder(folder, 1), targets)
    assert result["per_seed"][1]["summary"] == alone["summary"]  # the same program on the same device


def test_seeds_config_errors():
    with pytest.raises(schema.ConfigError, match=r"^seeds: must be distinct"):
        experiment_config.parse({"experiment": "reach", "seeds": [1, 1]})
    with pytest.raises(schema.ConfigError, match=r"^seeds.1: must be >= 0"):
        experiment_config.parse({"experiment": "reach", "seeds": [1, -2]})
    with pytest.raises(schema.ConfigError, match=r"^seed: set by seeds"):
        experiment_config.parse({"experiment": "reach", "seeds": [0, 1], "seed": 3})
