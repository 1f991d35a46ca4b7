"""Historical markings (jaxneat.innovation): one innovation number per (in, out) pair (or per pair and
generation), one node id per split connection within a generation, fresh ids, and the record's round trip
through arrays."""

import numpy as np

from jaxneat import NEAT, NEATConfig
from jaxneat.genome import validate
from jaxneat.innovation import InnovationRecord
from jaxneat.mutation import add_nodes
from test_neat_mutation import config, start


def test_innovation_record_reuses_numbers():
    c = config()  # ids: inputs 0-2, bias 3, outputs 4-5; initial pairs (0..3) x (4, 5) -> innovations 0..7
    _, record = start(1, c)
    assert record.next_innovation == 8
    innovations, record = record.connections(np.array([5, 0, 5, 1]), np.array([8, 7, 8, 4]))
    # New pairs get consecutive numbers (in (in, out) order), repeats the same number, known pairs theirs.
    assert innovations.tolist() == [9, 8, 9, 2] and record.next_innovation == 10
    again, unchanged = record.connections(np.array([5]), np.array([8]))
    assert again.tolist() == [9] and unchanged.next_innovation == 10
    nodes, record = record.split_node_ids(np.array([2, 9, 2]))
    assert nodes.tolist() == [6, 7, 6] and record.next_node_id == 8
    same, _ = record.split_node_ids(np.array([9]))
    assert same.tolist() == [7]
    fresh, record = record.fresh_node_ids(2)
    assert fresh.tolist() == [8, 9] and record.next_node_id == 10
    assert InnovationRecord.from_arrays(record.to_arrays()) == record


def test_same_split_in_one_generation_gets_the_same_node_id_and_innovations():
    c = config()
    pop, record = start(2, c)
    pop.conn_enabled[:, 1:] = False  # only connection 0 can be split
    pop, record = add_nodes(pop, np.ones(2, bool), c, np.random.default_rng(0), record, {})
    assert np.array_equal(pop.node_id[0], pop.node_id[1])
    assert np.array_equal(pop.conn_innovation[0], pop.conn_innovation[1])


def test_per_generation_numbers_are_new_for_pairs_created_in_an_earlier_generation():
    c = config()  # initial pairs (0..3) x (4, 5) -> innovations 0..7, numbered in generation 0
    _, record = start(1, c)
    record = record.new_generation()
    # known pairs of earlier generations get new numbers; a pair repeated within the generation one number
    innovations, record = record.connections(np.array([1, 5, 1, 5]), np.array([4, 8, 4, 8]), per_generation=True)
    assert innovations.tolist() == [8, 9, 8, 9] and record.next_innovation == 10
    again, record = record.connections(np.array([1, 0]), np.array([4, 4]), per_generation=True)
    assert again.tolist() == [8, 10] and record.next_innovation == 11
    # the next generation numbers them anew once more; whole-run lookups find each pair's latest number
    later, record = record.new_generation().connections(np.array([5, 1]), np.array([8, 4]), per_generation=True)
    assert later.tolist() == [12, 11]
    assert record.connections(np.array([1, 5, 0, 2]), np.array([4, 8, 4, 5]))[0].tolist() == [11, 12, 10, 5]
    restored = InnovationRecord.from_arrays(record.to_arrays())
    assert restored == record and restored.generation_first == record.generation_first == 11
    # files written before the generation counter existed hold two counters
    arrays = dict(record.to_arrays(), counters=record.to_arrays()["counters"][:2])
    assert InnovationRecord.from_arrays(arrays).generation_first == 0


def test_runs_numbered_per_generation_never_hold_a_pair_twice_in_a_genome():
    # the neat-python preset: deletions, new node ids, innovation numbers of one generation, random fitness
    c = NEATConfig.preset("neat-python", num_inputs=2, num_outputs=1, pop_size=100)
    assert c.innovation_scope == "generation"
    neat = NEAT(c)
    state = neat.init(0)
    rng = np.random.default_rng(0)
    for _ in range(25):
        state, _ = neat.tell(state, rng.random(c.pop_size))
        validate(state.population, one_number_per_pair=False)  # one gene per (in, out) pair in each genome
    assert some_pair_holds_several_numbers(state.population)


def some_pair_holds_several_numbers(pop) -> bool:
    """Whether some (in, out) pair holds more than one innovation number across the population's genomes."""
    keys = (pop.conn_in[pop.conn_valid].astype(np.int64) << 32) | pop.conn_out[pop.conn_valid]
    numbers = np.unique(np.stack([keys, pop.conn_innovation[pop.conn_valid]], 1), axis=0)
    return np.unique(numbers[:, 0]).size < len(numbers)
