"""Table I (experiments.table1): the table writer on a synthetic result, a small batched sweep equal to its
runs alone (host side exactly, outputs within float32 rounding), the config schema, and a tiny run resumed
bit for bit (the statistics: test_stats.py)."""

import json
import pathlib

import jax
import numpy as np
import pytest

from experiments import config as experiment_config
from experiments import runfolder, schema
from experiments import runner, table1
from experiments.datasets import Dataset
from jaxneat import NEAT
from jaxneat.batch import NEATBatch
from rounding import SHAPE_ATOL

CONFIGS = pathlib.Path(__file__).resolve().parent.parent / "experiments" / "configs"


def synthetic_history(peak_generation, peak, hidden, generations=10):
    best = [peak * min(g, peak_generation) / peak_generation for g in range(generations)]
    return [{"best_fitness": b, "mean_hidden_nodes": hidden + g / 10, "best_hidden_nodes": 2}
            for g, b in enumerate(best)]


def test_run_summary_and_the_table_writer_on_a_synthetic_result():
    history = synthetic_history(4, 0.8, 3.0)
    history[6]["best_fitness"] = 0.8005  # within the tolerance: the first peak stays at generation 4
    assert table1.run_summary(history, 0.001) == {"first_peak_generation": 4, "max_fitness": 0.8005,
                                                 "mean_hidden_nodes": 3.9, "best_hidden_nodes": 2}
    assert table1.run_summary(history, 0.0)["first_peak_generation"] == 6
    runs = {50: [table1.run_summary(synthetic_history(g, p, h), 0.0) for g, p, h in ((2, 0.5, 1.0), (4, 0.7, 3.0))],
            70: [table1.run_summary(synthetic_history(5, 0.9, 2.0), 0.0)]}
    rows = table1.size_rows(runs)
    first = rows[0]
    assert first["size"] == 50 and first["seeds"] == 2
    assert first["max_fitness"]["mean"] == pytest.approx(0.6)
    assert first["max_fitness"]["ci95"] == pytest.approx(12.7062 * 0.1, abs=1e-3)  # std 0.1414 / sqrt(2)
    assert first["first_peak_generation"]["mean"] == 3.0
    assert first["paper"] == {"first_peak_generation": 23, "max_fitness": 0.838, "mean_hidden_nodes": 4.22}
    assert rows[1]["paper"] is None
    text = table1.table_markdown(rows, 10, 0.0)
    lines = [line for line in text.splitlines() if line.startswith("| 50 ") or line.startswith("| 70 ")]
    assert lines[0] == ("| 50 | 2 | 3.0 ± 12.7 | 23 | 0.600 ± 1.271 | 0.838 | 2.90 ± 12.71 | 4.22 | 2.00 ± 0.00 |")
    assert lines[1] == "| 70 | 1 | 5.0 ± n/a | – | 0.900 ± n/a | – | 2.90 ± n/a | – | 2.00 ± n/a |"
    json.dumps(rows)  # metrics.json holds them


def test_a_small_batched_sweep_equals_its_runs_alone():
    """2 sizes x 2 seeds x 3 generations of the table1 setting: with the same fitness, each run's state is
    bit-identical batched and alone; the batched outputs are the run's own within float32 rounding."""
    rng = np.random.default_rng(3)
    dataset = Dataset(rng.uniform(-0.5, 0.6, (10, 2)).astype(np.float32),
                      rng.uniform(0.05, 0.2, (10, 9)).astype(np.float32), {})
    task = table1.PositionActivationTask(dataset)
    config = table1.Table1Config(sizes=(16, 24), seeds=2, generations=3)
    plan = table1.run_plan(config)
    assert plan == [(16, 0), (16, 1), (24, 0), (24, 1)]
    neats = [NEAT(config.neat_config(size)) for size, _ in plan]
    batch = NEATBatch(neats)
    together = batch.init([seed for _, seed in plan])
    alone = [n.init(seed) for n, (_, seed) in zip(neats, plan)]
    outputs = jax.jit(task.outputs)
    for _ in range(3):
        batched = batch.evaluate(task.outputs, batch.networks(together))
        for n, state, out in zip(neats, alone, batched):
            np.testing.assert_allclose(out, outputs(n.networks(state)), rtol=0, atol=SHAPE_ATOL)
        fitness = [task.score(out) for out in batched]
        together, _ = batch.tell(together, fitness)
        alone = [n.tell(state, f)[0] for n, state, f in zip(neats, alone, fitness)]
        for (size, seed), a, b in zip(plan, alone, together):
            for name, value in a.population.arrays().items():
                assert np.array_equal(value, getattr(b.population, name)), (size, seed, name)
            assert [h["best_fitness"] for h in a.history] == [h["best_fitness"] for h in b.history]
    assert all(0.0 < state.history[-1]["best_fitness"] < 1.0 for state in together)


def test_the_table1_config_is_validated():
    shipped = experiment_config.parse_text((CONFIGS / "table1.toml").read_text())
    assert isinstance(shipped, table1.Table1Config)
    assert (shipped.sizes, shipped.generations) == ((50, 100, 150, 200, 300, 500), 150) and shipped.seeds >= 10
    with pytest.raises(schema.ConfigError, match=r"^generatons: unknown key \(did you mean generations\?\)"):
        experiment_config.parse({"experiment": "table1", "generatons": 5})
    with pytest.raises(schema.ConfigError, match=r"^dataset.n_target: unknown key"):
        experiment_config.parse({"experiment": "table1", "dataset": {"n_target": 5}})
    with pytest.raises(schema.ConfigError, match=r"^neat.pop_size: set by sizes"):
        experiment_config.parse({"experiment": "table1", "neat": {"pop_size": 5}})
    with pytest.raises(schema.ConfigError, match=r"^sizes: must be distinct"):
        experiment_config.parse({"experiment": "table1", "sizes": [50, 50]})
    with pytest.raises(schema.ConfigError, match=r"^neat.weight_mutate_rat"):
        experiment_config.parse({"experiment": "table1", "neat": {"weight_mutate_rat": 0.5}})


TINY = """experiment = "table1"
description = "tiny"
sizes = [12, 16]
seeds = 2
generations = 4
[run]
checkpoint_every = 2
[dataset]
n_targets = 4
iterations = 100
[figures]
enabled = false
"""


def test_a_tiny_table1_run_resumes_bit_for_bit(tmp_path):
    config = experiment_config.parse_text(TINY)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    for folder in (whole, parts):
        runfolder.prepare(folder, config, config_name="tiny", source="test", source_text=TINY)
    runner.run(whole, echo=lambda line: None)
    lines = []
    with pytest.raises(runfolder.Interrupted):
        runner.run(parts, echo=lines.append, stop_after_generations=3)  # after generation 3: checkpoint at 2
    runfolder.prepare(parts, config, config_name="tiny", source="test", source_text=TINY, resume=True)
    runner.run(parts, echo=lines.append)
    assert any("resumed from checkpoints/gen0002 at generation 2" in line for line in lines)
    assert sum("[table1] gen " in line for line in lines) == 3 + 2  # one line per generation
    assert runfolder.read_json(whole / "history.json") == runfolder.read_json(parts / "history.json")
    metrics = runfolder.read_json(parts / "metrics.json")
    assert metrics["complete"] and [row["size"] for row in metrics["table1"]["rows"]] == [12, 16]
    assert (parts / "table1.md").read_text() == (whole / "table1.md").read_text()
    assert (parts / "table1.md").read_text().rstrip() in runfolder.summary(parts)  # `show` prints the table
    assert sorted(p.name for p in (parts / "checkpoints").iterdir()) == ["gen0004", "latest.json"]
    # Ctrl-C (a KeyboardInterrupt, here from the progress output) after generation 3: saved, though not due
    stopped = tmp_path / "stopped"
    runfolder.prepare(stopped, config, config_name="tiny", source="test", source_text=TINY)

    def ctrl_c_after_generation_3(line):
        if line.startswith("[table1] gen   2/"):
            raise KeyboardInterrupt

    with pytest.raises(runfolder.Stopped, match=r"^in stage evolve at generation 3, saved in checkpoints/gen0003$"):
        runner.run(stopped, echo=ctrl_c_after_generation_3)
    lines = []
    runner.run(stopped, echo=lines.append)
    assert "[table1] resumed from checkpoints/gen0003 at generation 3" in lines
    assert runfolder.read_json(whole / "history.json") == runfolder.read_json(stopped / "history.json")
