"""Figures of the arm as PNG files: the arm with its muscles at postures, hand (endpoint) tracks, and the
normalised muscle curves (the paper's Fig. 3). matplotlib is imported here only (`import jaxarm` does not).

Every function writes one PNG atomically (a temporary file in the same folder, then a rename) and returns
its path. Figures are built on `matplotlib.figure.Figure`, without pyplot's global state.
"""

import os
import pathlib
import tempfile

import jax
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from jaxarm import endpoint, force_length, force_velocity, joint_positions, muscle_attachment_points, passive_force

_FLEXOR_COLOUR = "#c0392b"
_EXTENSOR_COLOUR = "#2c6fbb"
_LINK_COLOUR = "#444444"


def _save(figure, path):
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(figure)
    handle, temporary = tempfile.mkstemp(suffix=".png", dir=path.parent)
    os.close(handle)
    try:
        figure.savefig(temporary, dpi=110, bbox_inches="tight")
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise
    return path


def draw_arm(ax, p, theta, activation=None, show_labels=False):
    """Draw the arm at posture theta (3,) rad on a matplotlib Axes: links, joints and the 9 muscle paths.

    Flexors are red, extensors blue; with `activation` (9,) in [0, 1] a muscle's line width and opacity grow
    with its activation. Axes are in m, base frame at the shoulder.
    """
    joints = np.asarray(joint_positions(p, theta))
    origins, insertions = (np.asarray(x) for x in muscle_attachment_points(p, theta))
    activation = np.full(9, 0.5) if activation is None else np.clip(np.asarray(activation), 0.0, 1.0)
    for i in range(9):
        colour = _FLEXOR_COLOUR if i % 2 == 0 else _EXTENSOR_COLOUR  # 1, 3, 5, 7, 9 flex; 2, 4, 6, 8 extend
        segment = np.stack([origins[i], insertions[i]])
        ax.plot(segment[:, 0], segment[:, 1], color=colour, linewidth=1.0 + 3.0 * activation[i],
                alpha=0.35 + 0.65 * activation[i], solid_capstyle="round", zorder=2)
        if show_labels:
            middle = segment.mean(axis=0)
            ax.annotate(str(i + 1), middle, fontsize=7, color=colour, ha="center", va="center", zorder=4)
    ax.plot([-0.08, 0.08], [0.0, 0.0], color=_LINK_COLOUR, linewidth=6, alpha=0.3, zorder=1)  # trunk
    ax.plot(joints[:, 0], joints[:, 1], color=_LINK_COLOUR, linewidth=3, zorder=3)
    ax.scatter(joints[:3, 0], joints[:3, 1], s=25, color="white", edgecolors=_LINK_COLOUR, zorder=5)
    ax.scatter(joints[3:, 0], joints[3:, 1], s=15, color=_LINK_COLOUR, zorder=5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def muscle_legend_handles():
    """Legend entries for the muscles `draw_arm` draws: the colours of flexors and extensors, and what the line
    width and opacity show."""
    return [Line2D([], [], color=_FLEXOR_COLOUR, linewidth=2.5, label="flexors 1, 3, 5, 7, 9"),
            Line2D([], [], color=_EXTENSOR_COLOUR, linewidth=2.5, label="extensors 2, 4, 6, 8"),
            Line2D([], [], color="grey", linewidth=1.0, alpha=0.5, label="width, opacity: activation")]


def _reach_limits(ax, p):
    reach = float(np.sum(np.asarray(p.link_lengths_m)))
    ax.set_xlim(-reach - 0.05, reach + 0.05)
    ax.set_ylim(-0.25, reach + 0.05)


def plot_postures(p, postures, path, activations=None, titles=None):
    """PNG of the arm at each posture (N, 3) rad, side by side, muscles drawn by `activations` (N, 9)."""
    postures = np.atleast_2d(np.asarray(postures))
    count = postures.shape[0]
    columns = min(count, 4)
    rows = -(-count // columns)
    figure = Figure(figsize=(3.6 * columns, 3.3 * rows))
    for k, theta in enumerate(postures):
        ax = figure.add_subplot(rows, columns, k + 1)
        draw_arm(ax, p, theta, None if activations is None else np.asarray(activations)[k], show_labels=k == 0)
        _reach_limits(ax, p)
        degrees = ", ".join(f"{v:.0f}" for v in np.degrees(theta))
        ax.set_title(titles[k] if titles is not None else f"theta = ({degrees}) deg", fontsize=9)
    figure.suptitle("Arm and muscle paths (red: flexors 1,3,5,7,9; blue: extensors 2,4,6,8)", fontsize=10)
    return _save(figure, path)


def plot_endpoint_tracks(p, tracks, path, labels=None, targets=None):
    """PNG of hand tracks: `tracks` is a sequence of joint-angle trajectories (T, 3) rad (e.g. the theta of a
    `rollout`); the arm is drawn at the start of the first track, each track ends in a dot; `targets`
    (K, 2) m are drawn as crosses."""
    figure = Figure(figsize=(6.4, 5.2))
    ax = figure.add_subplot(1, 1, 1)
    tracks = [np.asarray(track) for track in tracks]
    draw_arm(ax, p, tracks[0][0], np.zeros(9))
    colours = [f"C{k % 10}" for k in range(len(tracks))]
    for k, track in enumerate(tracks):
        hands = np.asarray(jax.vmap(lambda theta: endpoint(p, theta))(track.astype(p.dtype)))
        ax.plot(hands[:, 0], hands[:, 1], color=colours[k], linewidth=1.8,
                label=None if labels is None else labels[k], zorder=6)
        ax.scatter(hands[-1, 0], hands[-1, 1], color=colours[k], s=20, zorder=7)
    if targets is not None:
        targets = np.atleast_2d(np.asarray(targets))
        ax.scatter(targets[:, 0], targets[:, 1], marker="x", color="black", s=30, zorder=8, label="targets")
    _reach_limits(ax, p)
    if labels is not None or targets is not None:
        ax.legend(fontsize=8, loc="lower left")
    ax.set_title("Hand (endpoint) tracks", fontsize=10)
    return _save(figure, path)


def plot_muscle_curves(path):
    """PNG of the normalised force-length (active f_L, passive f_PE) and force-velocity (f_V) curves."""
    lengths = np.linspace(0.3, 1.7, 400)
    velocities = np.linspace(-1.0, 1.0, 400)
    figure = Figure(figsize=(9.0, 3.6))
    left = figure.add_subplot(1, 2, 1)
    left.plot(lengths, np.asarray(force_length(lengths)), label="active $f_L$ (De Groote 2016)")
    left.plot(lengths, np.asarray(passive_force(lengths)), label="passive $f_{PE}$ (Thelen 2003)")
    left.axvline(0.9, color="grey", linestyle=":", label="operating point at $\\theta_{ref}$")
    left.set_xlabel("normalised fibre length $l_M / l_{opt}$")
    left.set_ylabel("force / $F_{max}$")
    left.set_ylim(0.0, 1.25)
    left.legend(fontsize=8)
    right = figure.add_subplot(1, 2, 2)
    right.plot(velocities, np.asarray(force_velocity(velocities)), color="C2", label="$f_V$ (De Groote 2016)")
    right.axvline(0.0, color="grey", linewidth=0.8)
    right.set_xlabel("normalised fibre velocity $v_M / v_{max}$ (< 0: shortening)")
    right.set_ylabel("force / isometric force")
    right.legend(fontsize=8)
    figure.suptitle("Normalised muscle curves", fontsize=10)
    return _save(figure, path)

