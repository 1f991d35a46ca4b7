"""Reporters: hooks called by ``NEAT.run`` at the start, after every generation and at the end (as in
neat-python's reporting module). ``StdOutReporter`` prints one line per generation; ``Checkpointer`` saves
the state every few generations."""

from __future__ import annotations

import sys

from jaxneat.checkpoint import save_checkpoint


class Reporter:
    """Base class: override any of the hooks."""

    def start(self, neat, state) -> None:
        pass

    def generation(self, neat, state, info: dict) -> None:
        pass

    def end(self, neat, result) -> None:
        pass


def counted(n: int, noun: str) -> str:
    """"1 hidden node", "2 hidden nodes": `n` and the noun, plural unless n is 1."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def format_info(info: dict) -> str:
    """One line summarising a generation's ``info``."""
    parts = [
        f"gen {info['generation']:4d}",
        f"best {info['best_fitness']:.4f}",
        f"mean {info['mean_fitness']:.4f}",
        f"species {info['num_species']:3d}",
        f"hidden {info['mean_hidden_nodes']:.2f}",
        f"conns {info['mean_enabled_connections']:.2f}",
    ]
    if info.get("eval_seconds") is not None:
        parts.append(f"eval {1e3 * info['eval_seconds']:.1f} ms")
    parts.append(f"repro {1e3 * info['reproduction_seconds']:.1f} ms")
    notes = []
    if info["nonfinite_fitness"]:
        notes.append(f"{info['nonfinite_fitness']} non-finite fitness treated as worst")
    if info["grown_nodes"] or info["grown_conns"]:
        notes.append(f"capacity grown to {info['node_capacity']} nodes / {info['conn_capacity']} conns")
    if info["refused"]:
        notes.append(f"{info['refused']} mutations refused (max capacity)")
    if info["crossover_cycles"]:
        notes.append(f"{info['crossover_cycles']} crossover cycles prevented")
    if info["extinctions"]:
        notes.append("complete extinction: population reset")
    return " | ".join(parts) + ("  [" + "; ".join(notes) + "]" if notes else "")


class StdOutReporter(Reporter):
    """Print one line per generation (every ``every``-th generation) to ``stream`` (default stdout)."""

    def __init__(self, every: int = 1, stream=None):
        self.every = every
        self.stream = stream

    def _print(self, text: str) -> None:
        print(text, file=self.stream or sys.stdout, flush=True)

    def generation(self, neat, state, info: dict) -> None:
        if info["generation"] % self.every == 0 or info["nonfinite_fitness"] or info["refused"]:
            self._print(format_info(info))

    def end(self, neat, result) -> None:
        if result.best is not None:
            self._print(f"best genome: fitness {result.best.fitness:.6g}, {counted(result.best.num_hidden, 'hidden node')}"
                        f", {counted(result.best.num_enabled, 'enabled connection')} "
                        f"({'solved' if result.solved else 'not solved'} after {len(result.history)} "
                        "generations)")


class Checkpointer(Reporter):
    """Save a checkpoint to ``path`` every ``every`` generations and at the end of the run (atomically)."""

    def __init__(self, path, every: int = 10):
        self.path = path
        self.every = every

    def generation(self, neat, state, info: dict) -> None:
        if state.generation % self.every == 0:
            save_checkpoint(self.path, state)

    def end(self, neat, result) -> None:
        save_checkpoint(self.path, result.state)
