"""Experiment configs (experiments.config): defaults, validation errors with dotted paths, --set overrides,
the shipped configs, and the documented key tables (docs/configuration.md) against the schemas."""

import dataclasses
import inspect
import json
import pathlib
import re
import tomllib

import pytest

from experiments import config as experiment_config
from experiments import reach_experiment, schema
from experiments import datasets, tasks
from experiments.schema import ConfigError
from jaxneat import NEATConfig

ROOT = pathlib.Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "experiments" / "configs"


def parse(text):
    return experiment_config.parse_text(text)


def error_of(text_or_dict):
    with pytest.raises(ConfigError) as info:
        experiment_config.parse(text_or_dict) if isinstance(text_or_dict, dict) else parse(text_or_dict)
    return str(info.value)


def test_an_empty_config_is_the_defaults_and_they_validate():
    config = parse("")
    assert config == reach_experiment.ReachConfig()
    assert config.experiment == "reach"
    neat = config.controllers.position_angle.neat_config("p")
    assert (neat.num_inputs, neat.num_outputs) == (9, 3)  # theta + the target seen from three links
    for controller, overrides in ((config.controllers.position_angle, tasks.PA_NEAT_OVERRIDES),
                                  (config.controllers.angle_activation_working, tasks.AA_NEAT_OVERRIDES)):
        neat = controller.neat_config("p")
        assert all(getattr(neat, k) == v for k, v in overrides.items())  # the recommended settings
    assert list(config.trained_controllers()) == ["position_angle", "angle_activation_working"]
    paper = config.controllers.angle_activation_paper
    assert not paper.enabled and paper.features.inputs == ("fiber_length", "fiber_velocity", "dtheta")
    assert paper.neat_config("p").num_inputs == 21
    assert paper.neat_config("p") == NEATConfig.preset("paper", num_inputs=21, num_outputs=9)


def test_unknown_keys_are_named_by_their_dotted_path_with_a_suggestion():
    assert error_of("[evaluation]\nn_target = 3") == "evaluation.n_target: unknown key (did you mean n_targets?)"
    message = error_of("[[controllers.position_angle.stages]]\ngeneratons = 5")
    assert message == "controllers.position_angle.stages.0.generatons: unknown key (did you mean generations?)"
    assert error_of("colour = 1") == "colour: unknown key"
    message = error_of("[controllers.angle_activation_working.neat]\npop_sise = 5")
    assert message == "controllers.angle_activation_working.neat.pop_sise: unknown key (did you mean pop_size?)"
    assert error_of('experiment = "reech"').startswith("experiment: unknown kind 'reech'")
    assert "(did you mean reach?)" in error_of('experiment = "reech"')


def test_wrong_types_are_named():
    assert error_of('[evaluation]\nn_targets = "ten"') == "evaluation.n_targets: expected an integer, got 'ten'"
    assert error_of("[evaluation]\nn_targets = 3.0") == "evaluation.n_targets: expected an integer, got 3.0"
    assert error_of("[evaluation]\nn_targets = true") == "evaluation.n_targets: expected an integer, got True"
    assert error_of("[evaluation]\ntolerance_m = true") == "evaluation.tolerance_m: expected a number, got True"
    assert error_of("[figures]\nenabled = 1") == "figures.enabled: expected true or false, got 1"
    assert error_of("evaluation = 3") == "evaluation: expected a table, got 3"
    assert error_of('[evaluation]\ncombinations = "reference"') == (
        "evaluation.combinations: expected a list of strings, got 'reference'")
    assert error_of("[evaluation]\ncombinations = [1]") == "evaluation.combinations.0: expected a string, got 1"
    assert error_of("[controllers.position_angle]\nstages = [1]") == (
        "controllers.position_angle.stages.0: expected a table, got 1")
    assert error_of("[controllers.position_angle]\nneat = 3") == "controllers.position_angle.neat: expected a table, got 3"
    assert error_of("[arm]\nreference_fiber_length = nan") == "arm.reference_fiber_length: must be finite, got nan"


def test_values_out_of_range_or_choice_are_named():
    assert error_of("[evaluation]\nn_targets = 0") == "evaluation.n_targets: must be >= 1, got 0"
    assert error_of("[evaluation]\nrange_fraction = 0.0") == "evaluation.range_fraction: must be > 0.0, got 0.0"
    assert error_of("[evaluation]\nrange_fraction = 1.5") == "evaluation.range_fraction: must be <= 1.0, got 1.5"
    assert error_of('[arm]\nintegrator = "rk5"').startswith(
        "arm.integrator: must be one of 'semi_implicit_euler', 'rk4', got 'rk5' (did you mean rk4?)")
    assert error_of("[datasets.angle_activation_paper]\nlevels = [0.0, 2.0]") == (
        "datasets.angle_activation_paper.levels.1: must be <= 1.0, got 2.0")
    assert error_of('[controllers.angle_activation_working.features]\ninputs = ["theta", "omgea", "dtheta"]'
                    ).startswith("controllers.angle_activation_working.features.inputs.1: must be one of")
    assert error_of("[figures]\ntarget_offset_m = [0.1]") == "figures.target_offset_m: expected 2 values, got 1"
    assert error_of("[controllers.position_angle.neat]\npop_size = 1") == (
        "controllers.position_angle.neat.pop_size: must be >= 2, got 1")
    assert error_of('[controllers.position_angle.neat]\npreset = "nope"').startswith(
        "controllers.position_angle.neat.preset: unknown preset 'nope'")
    assert error_of("[controllers.position_angle.neat]\nnum_inputs = 7") == (
        "controllers.position_angle.neat.num_inputs: unknown key")


def test_constraints_between_keys():
    assert error_of("[evaluation]\nsteps = 5") == "evaluation.hold_steps: must be <= steps (5), got 10"
    message = error_of('[[controllers.angle_activation_working.stages]]\nfitness = "closed_loop"\nsteps = 4')
    assert message == "controllers.angle_activation_working.stages.0.hold_steps: must be <= steps (4), got 10"
    assert error_of('[[controllers.position_angle.stages]]\nfitness = "closed_loop"').startswith(
        "controllers.position_angle.stages.0.fitness: the Position-Angle network trains on its dataset only")
    assert error_of("[controllers.position_angle]\nstages = []") == (
        "controllers.position_angle.stages: needs at least one stage")
    assert error_of('[evaluation]\ncombinations = ["neat_pa+neat_aa_paper"]') == (
        "evaluation.combinations.0: 'neat_pa+neat_aa_paper' needs controllers.angle_activation_paper.enabled = true")
    assert error_of('[evaluation]\ncombinations = ["reference", "neat_pa_paper+classical"]') == (
        "evaluation.combinations.1: 'neat_pa_paper+classical' needs controllers.position_angle_paper.enabled = true")
    message = error_of('[controllers.position_angle]\nenabled = false\n[evaluation]\ncombinations = ["reference", '
                       '"dls+neat_aa_working"]\n[[controllers.angle_activation_working.stages]]\nfitness = '
                       '"closed_loop"')
    assert message == ("controllers.angle_activation_working.stages.0.position_angle: 'neat' needs "
                       "controllers.position_angle.enabled = true")
    assert error_of('[evaluation]\ncombinations = ["neat_pa+mlp"]').startswith(
        "evaluation.combinations.0: 'neat_pa+mlp': expected 'reference' or PA+AA")
    assert error_of('[evaluation]\ncombinations = ["reference", "reference"]').startswith(
        "evaluation.combinations: must be distinct")
    assert error_of('[controllers.angle_activation_working.features]\ninputs = ["theta", "omega"]') == (
        "controllers.angle_activation_working.features.inputs: must include dtheta or fiber_length_change "
        "(the commanded rotation)")
    assert error_of('[[controllers.angle_activation_working.stages]]\nfitness = "closed_loop"\n'
                    'near_target_boost = 4.0') == ("controllers.angle_activation_working.stages.0.near_target_boost: "
                                                   "only for regression stages, got 4.0 with fitness 'closed_loop'")
    assert error_of('[controllers.angle_activation_paper]\nenabled = true\n'
                    '[[controllers.angle_activation_paper.stages]]\nnear_target_boost = 1.0').startswith(
        "controllers.angle_activation_paper.stages.0.near_target_boost: only for Position-Angle nets")
    assert error_of("[controllers.position_angle]\nneat = { refine_every = 5 }").startswith(
        "controllers.position_angle.neat.refine_every: gradient refinement inside the NEAT loop is not part of "
        "reach runs")
    assert error_of("[controllers.angle_activation_paper]\nenabled = true\nrefine = { steps = 5 }") == (
        "controllers.angle_activation_paper.refine.steps: refinement runs the last stage's closed loop, but that "
        "stage's fitness is 'regression'")
    assert error_of("[controllers.angle_activation_working]\nrefine = { clip_norm = -1.0 }").startswith(
        "controllers.angle_activation_working.refine.clip_norm")
    assert error_of("[controllers.angle_activation_working]\nrecurrent = true\nneat = { refine_every = 5 }") == (
        "controllers.angle_activation_working.neat.refine_every: must be 0 with feed_forward = false (gradient "
        "refinement is for feed-forward networks), got 5")
    assert error_of("[controllers.angle_activation_paper]\nenabled = true\nrecurrent = true").startswith(
        "controllers.angle_activation_paper.stages.0.fitness: a recurrent network (recurrent = true) trains on "
        "closed-loop reaches only")
    assert error_of("[controllers.position_angle]\nneat = { feed_forward = false }").startswith(
        "controllers.position_angle.neat.feed_forward: set by the Angle-Activation controllers' recurrent option")


def test_the_recurrent_option_makes_the_neat_config_recurrent():
    config = experiment_config.parse_text("[controllers.angle_activation_working]\nrecurrent = true")
    assert not config.controllers.angle_activation_working.neat_config("c").feed_forward
    assert experiment_config.parse_text("").controllers.angle_activation_working.neat_config("c").feed_forward
    assert config.controllers.position_angle.neat_config("c").feed_forward


def test_only_controllers_an_evaluated_combination_uses_are_trained():
    def plan(combinations, aa_in_the_loop="neat"):
        config = experiment_config.resolve("[controllers.angle_activation_paper]\nenabled = true", assignments=[
            f"evaluation.combinations={json.dumps(combinations)}",
            f"controllers.angle_activation_working.stages.0.position_angle={aa_in_the_loop}"])
        return list(config.trained_controllers()), config.skipped_controllers()

    every = ["position_angle", "angle_activation_working", "angle_activation_paper"]
    assert plan(["reference"]) == ([], every)
    assert plan(["neat_pa+classical"]) == (["position_angle"], every[1:])
    # the working Angle-Activation net is evolved with the Position-Angle net in the loop: that one is needed too
    assert plan(["dls+neat_aa_working"]) == (every[:2], every[2:])
    assert plan(["dls+neat_aa_working"], "dls") == (every[1:2], [every[0], every[2]])
    assert plan(["reference", "dls+neat_aa_paper"]) == (every[2:], every[:2])


def test_a_partial_table_keeps_the_defaults_of_its_parent():
    config = parse("[controllers.angle_activation_paper]\nenabled = true\nneat = { pop_size = 30 }")
    paper = config.controllers.angle_activation_paper
    assert paper.enabled and paper.features == reach_experiment.PAPER_AA.features and paper.stages == reach_experiment.PAPER_AA.stages
    assert paper.neat == {"preset": "paper", "pop_size": 30}
    working = parse("[controllers.position_angle]\nneat = { pop_size = 30 }").controllers.position_angle
    assert working.neat == {**reach_experiment.PositionAngleControllerConfig().neat, "pop_size": 30}  # merged with defaults
    stage = parse("[[controllers.position_angle.stages]]\ngenerations = 7").controllers.position_angle.stages
    assert stage == (reach_experiment.StageConfig(generations=7),)


def test_set_overrides_are_toml_literals_on_dotted_paths():
    text = "[evaluation]\nn_targets = 5"
    config = experiment_config.resolve(text, seed=3, assignments=[
        "evaluation.n_targets=7", "controllers.position_angle.stages.0.generations=2",
        "evaluation.combinations=['reference']", "arm.integrator=rk4", 'description="a b"',
        "controllers.position_angle.neat.pop_size=20", "controllers.angle_activation_paper.enabled=true"])
    assert config.seed == 3 and config.evaluation.n_targets == 7
    assert config.controllers.position_angle.stages[0].generations == 2
    assert config.evaluation.combinations == ("reference",) and config.arm.integrator == "rk4"
    assert config.description == "a b" and config.controllers.position_angle.neat["pop_size"] == 20
    assert config.controllers.angle_activation_paper.enabled


@pytest.mark.parametrize("assignment, message", [
    ("evaluation.n_targets", "--set 'evaluation.n_targets': expected dotted.key=value"),
    ("=3", "--set '=3': expected dotted.key=value"),
    ("evaluation.n_targets=[1,", "--set evaluation.n_targets: '[1,' is not a TOML value"),
    ("evaluation.n_targets=true", "evaluation.n_targets: expected an integer, got True"),
    ("evaluation.n_targets=many", "evaluation.n_targets: expected an integer, got 'many'"),
    ("evaluaton.n_targets=3", "--set evaluaton.n_targets: evaluaton: unknown key (did you mean evaluation?)"),
    ("evaluation.n_targest=3", "evaluation.n_targest: unknown key (did you mean n_targets?)"),
    ("controllers.position_angle.stages.4.generations=3", "--set controllers.position_angle.stages.4.generations: "
                                                          "controllers.position_angle.stages.4 is not an item"),
    ("seed.x=3", "--set seed.x: seed is not a table"),
])
def test_bad_set_overrides_are_errors(assignment, message):
    with pytest.raises(ConfigError) as info:
        experiment_config.resolve("", assignments=[assignment])
    assert str(info.value).startswith(message)


def test_the_config_as_run_round_trips_through_json():
    config = experiment_config.resolve((CONFIGS / "smoke.toml").read_text(), assignments=["evaluation.n_targets=4"])
    again = experiment_config.parse(json.loads(json.dumps(schema.to_dict(config))))
    assert again == config
    assert schema.differences(schema.to_dict(config), schema.to_dict(again)) == []
    changed = schema.to_dict(experiment_config.resolve("", assignments=["evaluation.n_targets=4", "seed=2"]))
    assert schema.differences(schema.to_dict(experiment_config.parse({})), changed) == ["evaluation.n_targets", "seed"]


def test_shipped_configs_parse_and_describe_themselves():
    names = sorted(p.stem for p in CONFIGS.glob("*.toml"))
    assert {"quick", "paper", "smoke"} <= set(names)
    for name in names:
        config = parse((CONFIGS / f"{name}.toml").read_text())
        assert config.description and "\n" not in config.description


def test_quick_is_the_defaults():
    quick = parse((CONFIGS / "quick.toml").read_text())
    assert quick == dataclasses.replace(reach_experiment.ReachConfig(), description=quick.description)


def test_paper_config_trains_the_faithful_design_side_by_side():
    paper = parse((CONFIGS / "paper.toml").read_text())
    faithful = paper.controllers.angle_activation_paper
    assert faithful.enabled and faithful.features.inputs == ("fiber_length", "fiber_velocity", "dtheta")
    assert paper.controllers.position_angle_paper.features.target_frames == ("base",)
    assert list(paper.trained_controllers()) == ["position_angle", "angle_activation_working",
                                                 "angle_activation_recurrent", "position_angle_paper",
                                                 "angle_activation_paper"]
    recurrent, working = paper.controllers.angle_activation_recurrent, paper.controllers.angle_activation_working
    assert recurrent.recurrent and not working.recurrent
    assert (recurrent.features, recurrent.neat, recurrent.stages) == (working.features, working.neat, working.stages)
    assert not recurrent.neat_config("r").feed_forward and working.neat_config("w").feed_forward
    assert (paper.datasets.position_angle.n_targets, paper.datasets.position_angle.steps) == (31, 200)
    assert paper.datasets.angle_activation_paper.levels == (0.0, 0.5, 1.0)
    assert {"neat_pa_paper+neat_aa_paper", "neat_pa+neat_aa_working", "neat_pa+neat_aa_recurrent", "neat_pa+classical",
            "reference"} <= set(paper.evaluation.combinations)


def test_dataset_sections_are_keyword_parameters_of_their_builders_with_the_same_defaults():
    builders = {"position_angle": datasets.position_angle_paper,
                "angle_activation_working": datasets.angle_activation_working,
                "angle_activation_paper": datasets.angle_activation_paper,
                "closed_loop_reaches": datasets.closed_loop_reaches,
                "closed_loop_refinement": datasets.closed_loop_reaches}
    # the refinement's reaches: a larger set of another seed, so that it is not the stages' set
    own_defaults = {"closed_loop_refinement": {"n_long": 32, "n_short": 64, "seed": 2718}}
    assert {f.name for f in dataclasses.fields(reach_experiment.ReachDatasetsConfig)} == set(builders)
    for name, builder in builders.items():
        parameters = inspect.signature(builder).parameters
        table = getattr(reach_experiment.ReachDatasetsConfig(), name)
        for field in dataclasses.fields(table):
            assert field.name in parameters, (name, field.name)
            assert parameters[field.name].kind is inspect.Parameter.KEYWORD_ONLY
            default = own_defaults.get(name, {}).get(field.name, parameters[field.name].default)
            assert getattr(table, field.name) == default, (name, field.name)  # one default


def test_every_key_has_a_doc_and_its_default_is_a_toml_literal_of_it():
    rows = schema.key_rows(reach_experiment.ReachConfig)
    assert len({key for key, _, _ in rows}) == len(rows)
    for key, default, doc in rows:
        assert doc and "\n" not in doc, key
        if default != "unset":
            parsed = tomllib.loads(f"v = {default}")["v"]
            assert schema.toml_literal(parsed) == default, key
    keys = {key for key, _, _ in rows}
    assert {"evaluation.n_targets", "controllers.*.stages[].generations", "controllers.position_angle.neat",
            "datasets.closed_loop_reaches.seed", "run.checkpoint_every"} <= keys


@pytest.mark.parametrize("kind", ["reach", "table1", "claims"])
def test_the_documented_key_tables_are_up_to_date_with_the_schemas(kind):
    text = (ROOT / "docs" / "configuration.md").read_text()
    match = re.search(rf"<!-- config-keys: {kind} -->\n(.*?)<!-- end config-keys: {kind} -->", text, flags=re.S)
    assert match, f"docs/configuration.md lacks the generated key table of the {kind} experiment"
    assert match.group(1) == experiment_config.key_table(kind), (
        f"docs/configuration.md's {kind} table is stale: regenerate it with `python -m experiments config-doc "
        f"--experiment {kind}`")
