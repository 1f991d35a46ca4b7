"""Figures of a reach run (experiments.figures): each writes one readable, non-blank PNG atomically; the
network drawings name the inputs and outputs the features define, at the genome's node ids."""

import numpy as np
from matplotlib.image import imread

import jaxarm
from experiments import features, figures
from jaxneat import NEAT, NEATConfig
from jaxneat.genome import NODE_INPUT, NODE_OUTPUT

P = jaxarm.default_params()


def assert_png(path):
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert image[..., :3].std() > 0.01  # something is drawn
    assert [p.name for p in path.parent.iterdir() if p.suffix != ".png"] == []  # no temporary file left


def test_node_names_follow_the_feature_layout():
    pa = features.PositionAngleFeatures.for_arm(P, target_frames=("base", "hand"))
    names = figures.node_names(pa)
    assert [names[i] for i in range(pa.num_inputs)] == ["θ1", "θ2", "θ3", "x", "y", "x_h", "y_h"]
    assert pa.num_inputs not in names  # the bias node keeps its own label
    assert [names[pa.num_inputs + 1 + j] for j in range(3)] == ["Δθ1", "Δθ2", "Δθ3"]
    aa = features.AngleActivationFeatures.for_arm(P, inputs=("fiber_length", "fiber_velocity", "dtheta"))
    names = figures.node_names(aa)
    assert len(names) == aa.num_inputs + 9 == 30
    assert (names[0], names[9], names[18], names[20], names[22], names[30]) == ("l1", "v1", "Δθ1", "Δθ3", "e1", "e9")
    genome = NEAT(NEATConfig.preset("paper", num_inputs=aa.num_inputs, num_outputs=9, pop_size=2)).init(0) \
        .population.genome(0)
    inputs = genome.node_id[genome.node_kind == NODE_INPUT]
    outputs = genome.node_id[genome.node_kind == NODE_OUTPUT]
    assert set(names) == set(inputs.tolist()) | set(outputs.tolist())
    assert [names[int(i)] for i in outputs] == [f"e{j + 1}" for j in range(9)]


def test_network_drawing_grows_with_the_network(tmp_path):
    pa = features.PositionAngleFeatures.for_arm(P)
    genome = NEAT(NEATConfig.preset("paper", num_inputs=pa.num_inputs, num_outputs=3, pop_size=2)).init(0) \
        .population.genome(1)
    path = figures.network(genome, pa, tmp_path / "net.png", "position angle")
    assert path == tmp_path / "net.png"
    assert_png(path)
    # a fully connected 21-input net (the paper's Angle-Activation inputs): every node keeps 0.3 in of height
    aa = features.AngleActivationFeatures.for_arm(P, inputs=("fiber_length", "fiber_velocity", "dtheta"))
    big = NEAT(NEATConfig.preset("paper", num_inputs=aa.num_inputs, num_outputs=9, pop_size=2)).init(0) \
        .population.genome(0)
    large = figures.network(big, aa, tmp_path / "big.png", "a long title " * 12)  # wrapped, not cut off
    assert_png(large)
    small_height, large_height = imread(path).shape[0], imread(large).shape[0]
    assert large_height > 1.6 * small_height  # 22 nodes in the input layer against 10


def test_reach_sequence_draws_figs_8_to_10(tmp_path):
    steps = 12
    start = np.asarray(P.reference_posture_rad)
    theta = start + np.linspace(0.0, 1.0, steps + 1)[:, None] * np.radians([-20.0, 25.0, -10.0])
    activation = np.linspace(0.0, 0.3, steps + 1)[:, None] * np.ones(9)
    target = np.asarray(jaxarm.endpoint(P, start)) + np.array([-0.05, -0.15])
    paths = figures.reach_sequence(P, [("working", theta, activation), ("paper", theta[::-1], activation)],
                                   target, 4, tmp_path)
    assert [p.name for p in paths] == ["fig8_initial.png", "fig9_after_steps.png", "fig10_track.png"]
    for path in paths:
        assert_png(path)
    assert imread(paths[0]).shape[1] > 1.5 * imread(paths[0]).shape[0]  # two columns side by side


def test_fitness_curves_and_reach_errors(tmp_path):
    rows = [{"generation": g, "best_fitness": 0.5 + 0.01 * g, "mean_fitness": 0.4, "stage": "pa.0_regression"}
            for g in range(5)]
    rows += [{"generation": g, "best_fitness": None if g == 5 else 0.2, "mean_fitness": 0.1,
              "stage": "pa.1_closed_loop"} for g in range(5, 8)]
    assert_png(figures.fitness_curves({"position_angle": rows, "angle_activation_working": rows[:3]},
                                      tmp_path / "fitness.png", refined={"angle_activation_working": 0.6}))
    rng = np.random.default_rng(0)
    errors = {"reference": np.geomspace(0.2, 1e-3, 20)[:, None] * rng.uniform(0.5, 2.0, (1, 30)),
              "neat_pa+classical": np.full((20, 30), 0.05)}
    results = {name: {"summary": {"success_rate": 0.5, "median_error_m": 0.001}} for name in errors}
    two = figures.reach_errors(errors, results, 0.01, tmp_path / "errors.png")
    assert_png(two)
    errors.update({"dls+neat_aa_working": 0.5 * errors["reference"], "neat_pa+neat_aa_working": errors["reference"]})
    results.update({name: results["reference"] for name in errors})
    four = figures.reach_errors(errors, results, 0.01, tmp_path / "errors4.png")
    assert_png(four)  # one panel per combination, three to a row: two rows
    assert imread(four).shape[0] > 1.6 * imread(two).shape[0]
