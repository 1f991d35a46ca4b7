"""jaxneat.report: the generation line, which generations StdOutReporter prints, and when Checkpointer saves
(a state read back equal to the one saved)."""

import dataclasses
import io

import numpy as np

from jaxneat import NEAT, Checkpointer, NEATConfig, StdOutReporter, format_info, load_checkpoint
from jaxneat.report import counted

INFO = dict(generation=7, best_fitness=0.91234, mean_fitness=0.5, num_species=3, mean_hidden_nodes=1.25,
            mean_enabled_connections=4.5, eval_seconds=0.002, reproduction_seconds=0.0015, nonfinite_fitness=0,
            grown_nodes=0, grown_conns=0, node_capacity=16, conn_capacity=32, refused=0, crossover_cycles=0,
            extinctions=0)


def test_counted_is_plural_unless_one():
    assert [counted(n, "hidden node") for n in (0, 1, 2)] == ["0 hidden nodes", "1 hidden node", "2 hidden nodes"]


def test_the_generation_line_has_the_numbers_and_notes_only_what_happened():
    line = format_info(INFO)
    assert line.startswith("gen    7 | best 0.9123 | mean 0.5000 | species   3 | hidden 1.25 | conns 4.50")
    assert "eval 2.0 ms" in line and "repro 1.5 ms" in line and "[" not in line
    noted = format_info({**INFO, "nonfinite_fitness": 2, "grown_nodes": 1, "eval_seconds": None})
    assert "eval" not in noted
    assert "[2 non-finite fitness treated as worst; capacity grown to 16 nodes / 32 conns]" in noted


def test_stdout_reporter_prints_every_nth_generation_and_every_warning():
    stream = io.StringIO()
    reporter = StdOutReporter(every=5, stream=stream)
    for generation in range(11):
        reporter.generation(None, None, {**INFO, "generation": generation, "refused": int(generation == 3)})
    printed = [int(line.split()[1]) for line in stream.getvalue().splitlines()]
    assert printed == [0, 3, 5, 10]


def test_checkpointer_saves_every_nth_generation(tmp_path):
    state = NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=1, pop_size=10)).init(0)
    path = tmp_path / "run.npz"
    reporter = Checkpointer(path, every=3)
    reporter.generation(None, dataclasses.replace(state, generation=2), INFO)
    assert not path.exists()
    reporter.generation(None, dataclasses.replace(state, generation=3), INFO)
    loaded = load_checkpoint(path)
    assert loaded.generation == 3
    assert np.array_equal(loaded.population.conn_weight, state.population.conn_weight)
