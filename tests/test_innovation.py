"""Historical markings (jaxneat.innovation): one innovation number per (in, out) pair, one node id per split
connection within a generation, fresh ids, and the record's round trip through arrays."""

import numpy as np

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
