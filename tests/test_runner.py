"""Run orchestration (experiments.runner): a run interrupted anywhere and resumed ends with the same genomes
and metrics, bit for bit, as an uninterrupted one; the fitness restart between training stages."""

import json
import pathlib

import numpy as np
import pytest

from experiments import config as experiment_config
from experiments import datasets, reach_experiment, runfolder, training
from experiments import runner
from experiments.studies import refinement

SMOKE = pathlib.Path(__file__).resolve().parent.parent / "experiments" / "configs" / "smoke.toml"
TIMES = ("wall_s", "eval_s", "reproduction_s", "train_wall_s", "eval_seconds", "reproduction_seconds")


def without_times(value):
    if isinstance(value, dict):
        return {k: without_times(v) for k, v in value.items() if k not in TIMES}
    if isinstance(value, list):
        return [without_times(v) for v in value]
    return value


# The uninterrupted and resumed smoke runs end with a gradient refinement of the Angle-Activation net on 4
# reaches of its own: as many as the closed-loop stage's, so that scoring both nets on either set is one
# compiled program.
REFINE = ["controllers.angle_activation_working.refine.steps=3", "datasets.closed_loop_refinement.n_long=2",
          "datasets.closed_loop_refinement.n_short=2"]


def start(folder, text, resume=False, assignments=()):
    assignments = ["figures.enabled=false", *assignments]  # figures: tests/test_cli.py
    config = experiment_config.resolve(text, assignments=assignments)
    runfolder.prepare(folder, config, config_name="smoke", source=str(SMOKE), source_text=text, assignments=assignments,
                   resume=resume)


def results(folder):
    """Everything a run produced except wall times: metrics, histories, genomes."""
    folder = pathlib.Path(folder)
    files = {p.relative_to(folder).as_posix(): without_times(json.loads(p.read_text()))
             for p in sorted((folder / "controllers").glob("*.json"))}
    return without_times(json.loads((folder / "metrics.json").read_text())), files


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("straight")
    start(folder, SMOKE.read_text(), assignments=REFINE)
    runner.run(folder, echo=lambda line: None)
    return (*results(folder), folder)


def test_the_refinement_keeps_the_topology_and_the_better_net(uninterrupted):
    from jaxneat import load_genome

    folder = uninterrupted[2]
    evolved = load_genome(folder / "controllers" / "angle_activation_working.0_closed_loop.genome.json")
    refined = load_genome(folder / "controllers" / "angle_activation_working.refine.genome.json")
    record = json.loads((folder / "controllers" / "angle_activation_working.refine.json").read_text())
    for name in ("node_id", "node_kind", "node_activation", "conn_in", "conn_out", "conn_enabled", "conn_innovation"):
        np.testing.assert_array_equal(getattr(refined, name), getattr(evolved, name), err_msg=name)
    assert np.abs(refined.conn_weight - evolved.conn_weight).max() > 0 and record["reaches"] == 4
    assert record["accepted"] == (record["fitness_after"] > record["fitness_before"])
    controller = load_genome(folder / "controllers" / "angle_activation_working.genome.json")
    np.testing.assert_array_equal(controller.conn_weight, (refined if record["accepted"] else evolved).conn_weight)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["controllers"]["angle_activation_working"]["refine"] == record
    assert "  then 3 gradient steps: fitness " in runfolder.summary(folder)
    # held-out targets stay away from the refinement's reaches as from the training reaches
    refinement_targets = datasets.Dataset.load(folder / "datasets" / "closed_loop_refinement").targets
    held_out = np.asarray(metrics["evaluation"]["targets_m"])
    assert np.linalg.norm(held_out[:, None] - refinement_targets[None], axis=-1).min() >= \
        runner.config_as_run(folder).evaluation.min_distance_m


def test_the_refinement_study_reruns_the_controllers_evaluation_and_the_evolved_net(uninterrupted, capsys):
    folder = uninterrupted[2]
    result = refinement.compare(folder)
    evaluated = json.loads((folder / "metrics.json").read_text())["reach"]["neat_pa+neat_aa_working"]["summary"]
    # the run's own evaluation, from its files: the same program, shapes and device, so the same bits
    assert result["controller"] == evaluated and evaluated["n"] == 3
    # the evolved net is another net exactly when the refined one was kept
    assert (result["evolved"] != result["controller"]) == result["refine"]["accepted"]
    refinement.main([str(folder)])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "neat_pa + angle_activation_working, on each seed's held-out evaluation reaches"
    seed_row = [cell.strip() for cell in lines[2].split("|")]
    assert seed_row[0] == "0" and seed_row[-1] == str(result["refine"]["accepted"])


# Generations 1-3: PA stage 0, 4-5: PA stage 1, 6-7: AA closed loop; checkpoints every 2 generations. Stopping
# after 2 resumes from a mid-stage checkpoint; after 3, at the end of a stage not yet marked done; after 4, in
# a stage before its first checkpoint (it restarts from the previous stage's state); after 6, likewise in the
# closed-loop stage of the next controller.
@pytest.mark.parametrize("stop", [2, 3, 4, 6])
def test_an_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted, stop):
    text = SMOKE.read_text()
    start(tmp_path, text, assignments=REFINE)
    with pytest.raises(runfolder.Interrupted):
        runner.run(tmp_path, echo=lambda line: None, stop_after_generations=stop)
    assert not json.loads((tmp_path / "metrics.json").read_text())["complete"]
    lines = []
    start(tmp_path, text, resume=True, assignments=REFINE)
    runner.run(tmp_path, echo=lines.append)
    assert "stage datasets.position_angle: done before, skipped" in lines
    if stop == 2:
        assert "[position_angle 0_regression] resumed from checkpoints/position_angle.0_regression.npz at " \
               "generation 2" in lines
    metrics, files = results(tmp_path)
    assert metrics == uninterrupted[0]
    assert files == uninterrupted[1]


# A recurrent Angle-Activation network on the smoke config, cut down to 1 Position-Angle generation and 3
# closed-loop ones (checkpoints every 2): stopping after 3 generations resumes from its mid-stage checkpoint.
RECURRENT = [
    "controllers.angle_activation_working.recurrent=true",
    'controllers.position_angle.stages=[{fitness = "regression", generations = 1}]',
    'controllers.angle_activation_working.stages=[{fitness = "closed_loop", generations = 3, steps = 6, '
    'hold_steps = 3, position_angle = "neat"}]',
]


def test_a_recurrent_angle_activation_run_evaluates_and_resumes_to_the_uninterrupted_result(tmp_path):
    from jaxneat import load_genome

    text = SMOKE.read_text()
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    start(straight, text, assignments=RECURRENT)
    runner.run(straight, echo=lambda line: None)
    start(resumed, text, assignments=RECURRENT)
    with pytest.raises(runfolder.Interrupted):
        runner.run(resumed, echo=lambda line: None, stop_after_generations=3)
    lines = []
    start(resumed, text, resume=True, assignments=RECURRENT)
    runner.run(resumed, echo=lines.append)
    assert "[angle_activation_working 0_closed_loop] resumed from checkpoints/angle_activation_working." \
           "0_closed_loop.npz at generation 2" in lines
    assert results(resumed) == results(straight)
    saved = json.loads((straight / "controllers" / "angle_activation_working.genome.json").read_text())
    assert saved["network"] == "recurrent"
    assert json.loads((straight / "controllers" / "position_angle.genome.json").read_text())["network"] == \
        "feed_forward"
    load_genome(straight / "controllers" / "angle_activation_working.genome.json")  # validates as recurrent
    metrics = json.loads((straight / "metrics.json").read_text())
    evaluated = metrics["reach"]["neat_pa+neat_aa_working"]
    assert evaluated["summary"]["n"] == 3
    # the reach command's policy (loaded genome, one network) on the evaluation's batch of targets: the same
    # reaches; float32 rounding of another batch layout, as in tests/test_cli.py
    config = runner.config_as_run(straight)
    targets = metrics["evaluation"]["targets_m"] + [list(reach_experiment.figure_target(training.arm_params(config), config))]
    again = reach_experiment.reach_targets(straight, targets)
    for row, expected in zip(again["targets"], evaluated["targets"]):
        assert row["final_error_m"] == pytest.approx(expected["final_error_m"], rel=1e-5, abs=1e-7)


def test_resume_refuses_another_config(tmp_path):
    text = SMOKE.read_text()
    start(tmp_path, text)
    with pytest.raises(runfolder.RunError, match="differs .* at: seed"):
        start(tmp_path, "seed = 4\n" + text, resume=True)
    with pytest.raises(runfolder.RunError, match="exists and is not empty"):
        start(tmp_path, text)


def test_resume_reads_keys_the_run_predates_at_their_defaults(tmp_path):
    """A run folder saved before a key existed (here: a whole controller) resumes, since the default keeps the
    former behaviour; the same key at another value is a different config, named."""
    text = SMOKE.read_text()
    start(tmp_path, text)
    saved = json.loads((tmp_path / runfolder.CONFIG_AS_RUN).read_text())
    del saved["controllers"]["angle_activation_recurrent"]
    (tmp_path / runfolder.CONFIG_AS_RUN).write_text(json.dumps(saved))
    start(tmp_path, text, resume=True)
    with pytest.raises(runfolder.RunError, match=r"at: controllers\.angle_activation_recurrent\.enabled$"):
        start(tmp_path, text, resume=True, assignments=["controllers.angle_activation_recurrent.enabled=true"])


def test_a_run_of_classical_combinations_only_trains_nothing_and_evaluates(tmp_path):
    """With no NEAT part in any combination, no controller is trained and no training set is built: the
    held-out targets then exclude nothing, and the evaluation runs."""
    start(tmp_path, SMOKE.read_text(), assignments=['evaluation.combinations=["reference"]'])
    metrics = runner.run(tmp_path, echo=lambda line: None)
    assert list(metrics["reach"]) == ["reference"] and "summary" in metrics["reach"]["reference"]
    assert not (tmp_path / "controllers").exists() or not any((tmp_path / "controllers").glob("*.npz"))
    assert not (tmp_path / "datasets" / "position_angle.npz").exists()


def test_restart_fitness_clears_stagnation_and_the_best_genome():
    from jaxneat import NEAT, NEATConfig

    neat = NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=1, pop_size=20))
    state = neat.init(0)
    for _ in range(3):
        state, _ = neat.tell(state, np.linspace(0.0, 1.0, 20))
    fresh = training.restart_fitness(state)
    assert state.best_genome.fitness == 1.0 and fresh.best_genome is None
    assert np.all(fresh.species.best_fitness == -np.inf) and np.all(fresh.species.last_improved == state.generation)
    assert fresh.population is state.population and fresh.rng_state == state.rng_state
    following, info = neat.tell(fresh, np.full(20, 0.1))  # a lower fitness scale is the new best
    assert following.best_genome.fitness == 0.1 and info["stagnant_species"] == 0
