"""NEAT training stages of one controller, shared by the experiment kinds that train controllers.

A controller's schedule is a list of fitness stages (e.g. regression on its dataset, then closed-loop
reaching); the population carries over from stage to stage, each stage is a run-folder stage
`train.NAME.I_FITNESS` that checkpoints its NEAT state every few generations and resumes from it. When the
fitness changes, the species' stagnation records and the best genome start afresh (`restart_fitness`), since
fitness values of different stages are not comparable; the controller is the best genome of its last stage.
A closed-loop controller may then be refined by gradient (`refine_controller`, run-folder stage
`train.NAME.refine`): its weights and biases take Adam steps on the closed-loop cost through the arm's
dynamics, the topology kept, and the refined net becomes the controller if it scores higher.

Files of controller NAME in the run folder:

    checkpoints/NAME.STAGE.npz        NEAT state (`jaxneat.save_checkpoint`), every few generations
    controllers/NAME.genome.json      the evolved network (best genome of the last stage)
    controllers/NAME.STAGE.genome.json   best genome of each stage
    controllers/NAME.refine.genome.json, NAME.refine.json   the refined net and what its refinement measured
    controllers/NAME.history.json     one entry per generation (fitness, sizes, times, components)
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments.runfolder import RunFolder, Stopped, read_json, write_json
from experiments.schema import option
from jaxneat.checkpoint import load_checkpoint, save_checkpoint
from jaxneat.evaluate import genome_network
from jaxneat.genome_io import load_genome, save_genome
from jaxneat.neat import NEAT
from jaxneat.refine import refine_genome
from jaxneat.report import format_info


def restart_fitness(state):
    """`state` with the species' stagnation records and the best genome cleared, for a new fitness function
    (the species' best fitness under the old one would mark every species stagnant, and the old best genome
    would outrank every new one)."""
    species = dataclasses.replace(state.species, best_fitness=np.full(state.species.count, -np.inf),
                                  last_improved=np.full(state.species.count, state.generation, np.int64))
    return dataclasses.replace(state, species=species, best_genome=None)


def _champion_components(fitness, components) -> dict:
    score = np.where(np.isfinite(fitness), fitness, -np.inf)
    champion = int(np.argmax(score))
    return {k: float(np.asarray(v)[champion]) for k, v in components.items()}


def stage_key(index: int, stage) -> str:
    return f"{index}_{stage.fitness}"


def train(rf: RunFolder, name: str, neat_config, stages, make_task, seed: int, checkpoint_every: int, budget):
    """Evolve controller `name` through its `stages` (run-folder stages `train.NAME.I_FITNESS`); returns the
    best genome of the last stage. make_task(stage) -> a callable fitness with a `components` attribute."""
    neat = NEAT(neat_config)
    previous = None
    for index, stage in enumerate(stages):
        key = stage_key(index, stage)
        checkpoint = rf.file("checkpoints", f"{name}.{key}.npz")

        def work(stage=stage, key=key, checkpoint=checkpoint, previous=previous):
            if checkpoint.exists():
                state = load_checkpoint(checkpoint)
                rf.say(f"[{name} {key}] resumed from {rf.relative(checkpoint)} at generation {state.generation}")
            elif previous is None:
                state = neat.init(seed)
            else:
                state = restart_fitness(load_checkpoint(previous))
            task = make_task(stage)
            entries = lambda s: [h for h in s.history if h.get("stage") == f"{name}.{key}"]
            previous_wall = sum(h["wall_s"] for h in entries(state))
            done = lambda s: len(entries(s)) >= stage.generations or (
                stage.fitness_threshold is not None and entries(s)
                and entries(s)[-1]["best_fitness"] >= stage.fitness_threshold)
            first_generation = state.generation
            try:
                while not done(state):
                    start = time.perf_counter()
                    nets = neat.networks(state)  # from the population alone: the same after a resume
                    fitness = np.asarray(task(nets))
                    told, info = neat.tell(state, fitness, eval_seconds=time.perf_counter() - start)
                    entry = {**info, "stage": f"{name}.{key}",
                             "components": _champion_components(fitness, task.components),
                             "wall_s": time.perf_counter() - start}
                    parts = " ".join(f"{k} {v:.4g}" for k, v in entry["components"].items())
                    rf.say(generation_line(f"[{name} {key}]", info),
                           f"[{name} {key}] {format_info(info)} | champion {parts}")
                    # one assignment, after the line: a Ctrl-C anywhere leaves `state` a whole generation's
                    # (saved below), and a generation printed but not in it is run again by --resume
                    state = dataclasses.replace(told, history=told.history[:-1] + (entry,))
                    if done(state) or len(entries(state)) % checkpoint_every == 0:
                        save_checkpoint(checkpoint, state)
                    budget.tick()
            except KeyboardInterrupt:
                if state.generation > first_generation:
                    save_checkpoint(checkpoint, state)
                saved = f", saved in {rf.relative(checkpoint)}" if checkpoint.exists() else ""
                raise Stopped(f"in stage train.{name}.{key} at generation {state.generation} ({len(entries(state))} "
                              f"of its {stage.generations} done{saved})") from None
            best = neat.best(state)
            recurrent = not neat_config.feed_forward
            save_genome(rf.file("controllers", f"{name}.{key}.genome.json"), best, recurrent)
            save_genome(rf.file("controllers", f"{name}.genome.json"), best, recurrent)
            own = entries(state)
            write_json(rf.file("controllers", f"{name}.history.json"), [_history_row(h) for h in state.history])
            return {"previous_wall_s": previous_wall, "generations": len(own)}  # earlier sessions count too

        rf.stage(f"train.{name}.{key}", work)
        previous = checkpoint
    return previous


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """Gradient refinement of an evolved closed-loop controller after its last stage (`refine_controller`)."""

    steps: int = option(0, "Adam steps on the closed-loop cost of datasets.closed_loop_refinement's reaches, "
                        "through the arm's dynamics, after the last stage (0: no refinement)", low=0)
    learning_rate: float = option(0.005, "Adam learning rate", low=0.0, low_open=True)
    clip_norm: float = option(1.0, "every gradient is first clipped to this global norm (0: not clipped)", low=0.0)


def refine_controller(rf: RunFolder, name: str, neat_config, refine: RefineConfig, last_stage: str, tasks) -> None:
    """Refine controller `name`'s evolved net (run-folder stage `train.NAME.refine`): `refine.steps` Adam steps
    (`jaxneat.refine.refine_genome`) on the closed-loop cost of `tasks["refinement"]` (a
    `experiments.tasks.ClosedLoopTask`). The refined net replaces the best genome of stage `last_stage` as the
    controller only if its fitness on those reaches is higher; `tasks["training"]`, the last stage's own
    fitness, scores both nets for the record (and gives the refined genome its fitness)."""
    def work():
        evolved = load_genome(rf.path / "controllers" / f"{name}.{last_stage}.genome.json")
        start = time.perf_counter()
        neat = NEAT(dataclasses.replace(neat_config, refine_steps=refine.steps, refine_learning_rate=refine.learning_rate,
                                        refine_clip_norm=refine.clip_norm))
        refinement_task, training_task = tasks["refinement"], tasks["training"]
        refined = refine_genome(neat, evolved, refinement_task.refinement(), min_batch=1)
        nets = [single_network(genome, neat_config) for genome in (evolved, refined)]
        both = jax.tree.map(lambda *leaves: jnp.stack(leaves), *nets)
        before, after = np.asarray(refinement_task(both), np.float64)
        training = np.asarray(training_task(both), np.float64)
        accepted = bool(after > before)
        refined = dataclasses.replace(refined, fitness=float(training[1]))
        recurrent = not neat_config.feed_forward
        save_genome(rf.file("controllers", f"{name}.refine.genome.json"), refined, recurrent)
        save_genome(rf.file("controllers", f"{name}.genome.json"), refined if accepted else evolved, recurrent)
        record = {"steps": refine.steps, "learning_rate": refine.learning_rate, "clip_norm": refine.clip_norm,
                  "reaches": int(refinement_task.targets.shape[0]), "fitness_before": float(before),
                  "fitness_after": float(after), "training_fitness_before": float(training[0]),
                  "training_fitness_after": float(training[1]), "accepted": accepted,
                  "wall_s": time.perf_counter() - start}
        write_json(rf.file("controllers", f"{name}.refine.json"), record)
        kept = "refined net kept" if accepted else "evolved net kept"
        rf.say(f"[{name} refine] fitness {before:.4f} -> {after:.4f} on {record['reaches']} reaches: {kept}",
               f"[{name} refine] fitness on {record['reaches']} refinement reaches {before:.4f} -> {after:.4f}, on the "
               f"training reaches {training[0]:.4f} -> {training[1]:.4f} ({refine.steps} Adam steps): {kept}")
        return {}

    rf.stage(f"train.{name}.refine", work)


def generation_line(prefix: str, info: dict) -> str:
    """The printed line of a NEAT generation (`NEAT.tell`'s info): the numbers to follow a run by; the log has
    them all (`jaxneat.report.format_info`)."""
    nonfinite = f" | {info['nonfinite_fitness']} non-finite" if info["nonfinite_fitness"] else ""
    return (f"{prefix} gen {info['generation']:3d} | best {info['best_fitness']:.4f} | mean {info['mean_fitness']:.4f} "
            f"| species {info['num_species']} | hidden {info['mean_hidden_nodes']:.2f}{nonfinite}")


def _history_row(entry: dict) -> dict:
    keep = ("generation", "stage", "best_fitness", "mean_fitness", "num_species", "mean_hidden_nodes",
            "mean_enabled_connections", "best_hidden_nodes", "best_enabled_connections", "nonfinite_fitness",
            "eval_seconds", "reproduction_seconds", "wall_s", "components")
    return {k: entry[k] for k in keep if k in entry}


def arm_params(config):
    """The arm of a config's `arm` table (`schema.ArmConfig`)."""
    return jaxarm.default_params(integrator=config.arm.integrator,
                                 reference_fiber_length=config.arm.reference_fiber_length)


def controller_files(folder, name: str) -> tuple[pathlib.Path, pathlib.Path]:
    """(genome, features) files of controller `name` in a run folder."""
    folder = pathlib.Path(folder)
    return folder / "controllers" / f"{name}.genome.json", folder / "controllers" / f"{name}.features.json"


def controller_metrics(rf: RunFolder, name: str, controller) -> dict:
    """Training results of controller `name`, from its files (so the same after a resume)."""
    history = read_json(rf.path / "controllers" / f"{name}.history.json")
    genome = load_genome(controller_files(rf.path, name)[0])
    stages = []
    for index, stage in enumerate(controller.stages):
        key = stage_key(index, stage)
        rows = [h for h in history if h["stage"] == f"{name}.{key}"]
        best = max(range(len(rows)), key=lambda i: rows[i]["best_fitness"] if rows[i]["best_fitness"] is not None
                   else -math.inf)
        stages.append({
            "name": key, "fitness": stage.fitness, "generations": len(rows),
            "best_fitness": rows[best]["best_fitness"], "best_generation": rows[best]["generation"],
            "components": rows[best]["components"],
            "wall_s": rf.metrics["stages"][f"train.{name}.{key}"]["wall_s"],
            "eval_s": sum(h["eval_seconds"] for h in rows), "reproduction_s": sum(h["reproduction_seconds"] for h in rows),
        })
    neat_config = controller.neat_config(f"controllers.{name}")
    refine_file = rf.path / "controllers" / f"{name}.refine.json"
    refine = read_json(refine_file) if refine_file.exists() else None
    return {
        "best_fitness": genome.fitness, "fitness": controller.stages[-1].fitness,
        "generations": sum(s["generations"] for s in stages), "pop_size": neat_config.pop_size,
        "num_inputs": neat_config.num_inputs, "num_outputs": neat_config.num_outputs,
        "hidden_nodes": genome.num_hidden, "enabled_connections": genome.num_enabled,
        "train_wall_s": sum(s["wall_s"] for s in stages), "eval_s": sum(s["eval_s"] for s in stages),
        "reproduction_s": sum(s["reproduction_s"] for s in stages),
        "genome": rf.relative(controller_files(rf.path, name)[0]), "stages": stages,
        **({"refine": refine} if refine else {}),
    }


def single_network(genome, neat_config, own_size=False):
    """The compiled network of one genome without the population axis: `jaxneat.network.Networks`, or
    `jaxneat.recurrent.RecurrentNetworks` for a recurrent config. At the config's capacities (unless the genome
    outgrew them), so that the nets of every seed have one shape and a program run once per seed (the
    evaluation, the scoring of a refinement, the `reach` command) compiles once per config, not once per genome
    size. `own_size`: at the genome's own power-of-two bucket instead, for a net that runs in every generation
    of a training stage (the closed-loop stages' Position-Angle net: padded to the capacities, a generation took
    6 % longer, docs/results.md)."""
    capacities = {} if own_size else {"node_capacity": neat_config.node_capacity,
                                      "conn_capacity": neat_config.conn_capacity}
    return genome_network(genome, NEAT(neat_config).activations, recurrent=not neat_config.feed_forward, **capacities)
