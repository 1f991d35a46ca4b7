"""Figures of a reach run as PNG files: the paper's Figs. 8-10, fitness curves, the evolved networks and a
reach-error summary. Every function writes one PNG atomically and returns its path (matplotlib `Figure`s,
no pyplot state; the arm itself is drawn by `jaxarm.plot.draw_arm`).

- `reach_sequence` (Figs. 8-10 of the paper, section III.E): the arm at its initial posture with no
  activation and the target (the paper's (-0.05, -0.15) m from the hand), the posture after a few control
  steps with the hand track so far, and the whole hand track to the target; one column per design.
- `fitness_curves`: best and mean fitness per generation of every trained controller, stages marked.
- `network`: `jaxneat.draw` of an evolved genome with its inputs and outputs named.
- `reach_errors`: hand-target error against control step, one panel per controller combination: the
  median over the held-out reaches and the 10-90 % band, the other combinations' medians, the tolerance.
"""

from __future__ import annotations

import io
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

import jaxarm
from experiments.features import BLOCK_SIZES, PositionAngleFeatures
from jaxarm.plot import draw_arm, muscle_legend_handles
from jaxneat.draw import draw
from jaxneat.genome_io import write_atomically
from jaxneat.report import counted

_BLOCK_SYMBOLS = {
    "theta": "θ", "omega": "ω", "activation": "a", "previous_excitation": "e'", "fiber_length": "l",
    "fiber_velocity": "v", "dtheta": "Δθ", "fiber_length_change": "Δl",
}


def save_png(figure, path) -> pathlib.Path:
    """Write `figure` to `path` as a PNG, atomically (its folder created); returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    write_atomically(path, buffer.getvalue())
    return path


_endpoints = jax.jit(jax.vmap(jaxarm.endpoint, in_axes=(None, 0)))


def _hands(p, theta):
    """Hand positions (T, 2) m of a joint-angle track (T, 3) rad."""
    return np.asarray(_endpoints(p, jnp.asarray(theta, p.dtype)))


def _limits(ax, p):
    reach = float(np.sum(np.asarray(p.link_lengths_m)))
    ax.set_xlim(-reach - 0.05, reach + 0.05)
    ax.set_ylim(-0.3, reach + 0.05)


def _relative(target, hand) -> str:
    dx, dy = np.asarray(target) - np.asarray(hand)
    return f"target - hand = ({dx:+.3f}, {dy:+.3f}) m"


def reach_sequence(p, tracks, target, partial_steps: int, folder) -> list[pathlib.Path]:
    """Figs. 8-10 in `folder` (fig8_initial.png, fig9_after_steps.png, fig10_track.png) from `tracks`, a list
    of (label, theta (T + 1, 3) rad, activation (T + 1, 9)) of one reach each, starting at step 0, towards
    `target` (2,) m."""
    folder = pathlib.Path(folder)
    target = np.asarray(target, np.float64)
    steps = min(len(theta) for _, theta, _ in tracks) - 1
    shown = min(partial_steps, steps)
    dt = float(p.control_interval_s)
    panels = [
        ("fig8_initial.png", 0, "Fig. 8: initial posture, no muscle activation"),
        ("fig9_after_steps.png", shown, f"Fig. 9: after {shown} control steps ({shown * dt:.2f} s)"),
        ("fig10_track.png", steps, f"Fig. 10: hand track over {steps} steps ({steps * dt:.1f} s)"),
    ]
    hand_tracks = [_hands(p, theta[:steps + 1]) for _, theta, _ in tracks]
    paths = []
    for name, step, title in panels:
        figure = Figure(figsize=(4.6 * len(tracks), 4.4))
        for column, (label, theta, activation) in enumerate(tracks):
            ax = figure.add_subplot(1, len(tracks), column + 1)
            draw_arm(ax, p, np.asarray(theta[step]), np.asarray(activation[step]))
            hands = hand_tracks[column][:step + 1]
            if step:
                ax.plot(hands[:, 0], hands[:, 1], ".", color="tab:blue", markersize=4, zorder=6, label="hand track")
            ax.scatter(*target, color="red", s=40, zorder=7, label="target")
            _limits(ax, p)
            ax.set_title(f"{label}\n{_relative(target, hands[-1])}", fontsize=9)
        handles = ax.get_legend_handles_labels()[0] + muscle_legend_handles()  # below the panels: none hidden
        columns = min(len(handles), 3 * len(tracks))
        figure.legend(handles=handles, loc="lower center", ncol=columns, fontsize=7, frameon=False)
        figure.suptitle(title, fontsize=10)
        figure.tight_layout(rect=(0, 0.04 + 0.04 * -(-len(handles) // columns), 1, 1))
        paths.append(save_png(figure, folder / name))
    return paths


def fitness_curves(histories: dict, path, refined: dict | None = None) -> pathlib.Path:
    """Best and mean fitness per generation of each controller: histories {name: rows}, a row per generation
    with generation, best_fitness, mean_fitness, stage (as in CONTROLLER.history.json); refined {name:
    fitness}: a controller refined by gradient after its last generation, marked there with that fitness."""
    figure = Figure(figsize=(5.2 * len(histories), 3.8))
    for column, (name, rows) in enumerate(histories.items()):
        ax = figure.add_subplot(1, len(histories), column + 1)
        generation = np.array([r["generation"] for r in rows])
        as_float = lambda key: np.array([np.nan if r[key] is None else r[key] for r in rows], np.float64)
        ax.plot(generation, as_float("best_fitness"), color="tab:red", label="best")
        ax.plot(generation, as_float("mean_fitness"), color="tab:blue", label="mean")
        if name in (refined or {}):
            ax.plot([generation[-1]], [refined[name]], marker="*", markersize=11, color="tab:green", linestyle="",
                    label="refined by gradient")
        stages = [(i, r["stage"]) for i, r in enumerate(rows) if i == 0 or r["stage"] != rows[i - 1]["stage"]]
        for i, stage in stages:
            ax.axvline(generation[i] - 0.5, color="grey", linestyle=":", linewidth=1)
            ax.text(generation[i] - 0.3, 1.0, stage.split(".", 1)[1], fontsize=7, va="top", color="grey")
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness")
        ax.set_title(name.replace("_", " "), fontsize=10)
        ax.legend(fontsize=8, loc="lower right")
    figure.suptitle("NEAT fitness per generation (a new stage restarts the fitness)", fontsize=10)
    return save_png(figure, path)


def node_names(features) -> dict[int, str]:
    """{node id: name} of a controller's inputs and outputs (ids: inputs, the bias node, then outputs)."""
    if isinstance(features, PositionAngleFeatures):
        inputs = [f"θ{j + 1}" for j in range(3)]
        for frame in features.target_frames:  # short labels: they stand beside the node circles
            suffix = {"base": "", "upper_arm": "_ua", "forearm": "_fa", "hand": "_h"}[frame]
            inputs += [f"x{suffix}", f"y{suffix}"]
        outputs = [f"Δθ{j + 1}" for j in range(3)]
    else:
        inputs = [f"{_BLOCK_SYMBOLS[b]}{j + 1}" for b in features.inputs for j in range(BLOCK_SIZES[b])]
        outputs = [f"e{j + 1}" for j in range(9)]
    names = {i: n for i, n in enumerate(inputs)}
    names.update({len(inputs) + 1 + j: n for j, n in enumerate(outputs)})
    return names


def network(genome, features, path, name: str) -> pathlib.Path:
    """`jaxneat.draw` of `genome`, inputs and outputs named after the controller's `features`."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    fitness = "" if genome.fitness is None else f"fitness {genome.fitness:.4f}, "
    draw(genome, buffer, title=f"{name}: {fitness}{counted(genome.num_hidden, 'hidden node')}, "
                               f"{counted(genome.num_enabled, 'enabled connection')}", node_names=node_names(features))
    write_atomically(path, buffer.getvalue())
    return path


def reach_errors(errors: dict, results: dict, tolerance_m: float, path) -> pathlib.Path:
    """Hand-target error (mm, log scale) against control step, one panel per combination (shared axes): its
    median and 10-90 % band over the held-out reaches, the other combinations' medians in grey for comparison,
    the success tolerance; errors {combination: (T, n) m}, results {combination: {"summary": ...}}."""
    columns = min(len(errors), 3)
    rows = -(-len(errors) // columns)
    figure = Figure(figsize=(3.6 * columns + 0.6, 2.9 * rows + 0.8))
    axes = figure.subplots(rows, columns, sharex=True, sharey=True, squeeze=False).ravel()
    error_mm = {name: 1e3 * np.asarray(error, np.float64) for name, error in errors.items()}
    for k, (combination, error) in enumerate(error_mm.items()):
        ax = axes[k]
        step = np.arange(1, error.shape[0] + 1)
        for other, other_error in error_mm.items():
            if other != combination:
                ax.plot(step, np.median(other_error, axis=1), color="0.7", linewidth=1)
        low, median, high = np.percentile(error, [10, 50, 90], axis=1)
        ax.fill_between(step, low, high, color=f"C{k}", alpha=0.25, linewidth=0, label="10-90 % of the reaches")
        ax.plot(step, median, color=f"C{k}", linewidth=2, label="median")
        ax.axhline(1e3 * tolerance_m, color="black", linestyle="--", linewidth=1, label="tolerance")
        ax.set_yscale("log")
        summary = results[combination]["summary"]
        ax.set_title(f"{combination}\nheld {100 * summary['success_rate']:.0f} %, median "
                     f"{1e3 * summary['median_error_m']:.2f} mm", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        if k % columns == 0:
            ax.set_ylabel("hand-target error (mm)")
        if k >= len(errors) - columns:
            ax.set_xlabel("control step (50 ms)")
            ax.tick_params(labelbottom=True)
    for ax in axes[len(errors):]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    if len(errors) > 1:
        handles.append(Line2D([], [], color="0.7", linewidth=1))
        labels.append("the other combinations' medians")
    figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    figure.suptitle("Closed-loop reaching on held-out targets", fontsize=10)
    figure.tight_layout(rect=(0, 0.06, 1, 1))
    return save_png(figure, path)
