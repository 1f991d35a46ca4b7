"""Drawing a genome's network with matplotlib: inputs (and the bias node) on the left, hidden nodes in
layers by depth (longest path from the inputs; shortest path for a recurrent genome with cycles), outputs
on the right. Enabled connections are solid, disabled ones dashed grey; line width and opacity grow with
|weight|; positive weights are red, negative blue."""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure  # no pyplot: no global backend or figure state
from matplotlib.lines import Line2D

from jaxneat.activations import ACTIVATION_NAMES
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Genome
from jaxneat.graph import has_cycle, longest_paths, shortest_paths


def layout(genome: Genome) -> dict[int, tuple[float, float]]:
    """(x, y) of every node id: x the layer (0 for inputs, last for outputs), y spread within the layer."""
    ids = genome.node_id
    index = {int(n): i for i, n in enumerate(ids)}
    src = np.array([index[int(a)] for a in genome.conn_in], np.int64)
    dst = np.array([index[int(b)] for b in genome.conn_out], np.int64)
    sources = np.isin(genome.node_kind, (NODE_INPUT, NODE_BIAS))
    if has_cycle(len(ids), src[None], dst[None], np.ones((1, len(src)), bool))[0]:
        depth = shortest_paths(sources[None], src, dst)[0]
    else:
        depth = longest_paths((~sources)[None], src, dst, np.zeros_like(src))[0]
    outputs = genome.node_kind == NODE_OUTPUT
    last = int(depth[~outputs].max(initial=0)) + 1
    depth = np.where(outputs, max(last, int(depth.max(initial=1))), depth)
    positions = {}
    for layer in np.unique(depth):
        members = np.flatnonzero(depth == layer)
        ys = np.linspace(0.0, 1.0, members.size + 2)[1:-1]
        for y, i in zip(ys, members):
            positions[int(ids[i])] = (float(layer), float(y))
    return positions


def draw(genome: Genome, path, title: str | None = None, node_names: dict[int, str] | None = None) -> None:
    """Write a PNG of ``genome``'s network to ``path``.

    The figure grows with the network (its height with the largest layer, its width with the number of
    layers), so that every node keeps its room; input and bias labels stand left of their nodes, output
    labels right of them, hidden nodes carry their activation below. A connection's width and opacity grow
    with |weight| and the strongest are drawn on top, so the main paths stand out of a dense network.
    """
    positions = layout(genome)
    node_names = node_names or {}
    layers = max(x for x, _ in positions.values()) + 1
    tallest = max(sum(1 for x, _ in positions.values() if x == layer) for layer in range(int(layers)))
    width, height = 2.6 + 1.9 * layers, max(3.6, 1.6 + 0.3 * tallest)  # inches: 0.3 in per node of a layer
    fig = Figure(figsize=(width, height))
    ax = fig.subplots()
    strength = np.abs(np.asarray(genome.conn_weight, np.float64))
    strength = strength / (strength.max(initial=0.0) or 1.0)
    for c in np.argsort(strength, kind="stable"):  # the strongest last, on top
        a, b, w, enabled = genome.conn_in[c], genome.conn_out[c], genome.conn_weight[c], genome.conn_enabled[c]
        (x0, y0), (x1, y1) = positions[int(a)], positions[int(b)]
        if enabled:
            style = dict(color="tab:red" if w > 0 else "tab:blue", lw=0.3 + 2.7 * strength[c],
                         alpha=0.12 + 0.78 * strength[c], linestyle="-")
        else:
            style = dict(color="grey", lw=0.5, alpha=0.25, linestyle="--")
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0), zorder=1 + strength[c],
                    arrowprops=dict(arrowstyle="-|>", mutation_scale=7, shrinkA=5, shrinkB=5, **style))
    colours = {NODE_INPUT: "#cfe8cf", NODE_BIAS: "#e8e8e8", NODE_HIDDEN: "#fff2c2", NODE_OUTPUT: "#cfdcf0"}
    for n, kind, act in zip(genome.node_id, genome.node_kind, genome.node_activation):
        x, y = positions[int(n)]
        kind = int(kind)
        ax.scatter([x], [y], s=90, color=colours[kind], edgecolor="black", linewidth=0.8, zorder=5)
        label = node_names.get(int(n), "1 (bias)" if kind == NODE_BIAS else str(int(n)))
        if kind in (NODE_INPUT, NODE_BIAS):
            ax.text(x - 0.07, y, label, ha="right", va="center", fontsize=8, zorder=6)
        elif kind == NODE_OUTPUT:
            ax.text(x + 0.07, y, f"{label}  {ACTIVATION_NAMES[int(act)]}", ha="left", va="center", fontsize=8,
                    zorder=6)
        else:
            ax.text(x, y - 0.025, f"{label}\n{ACTIVATION_NAMES[int(act)]}", ha="center", va="top", fontsize=6,
                    zorder=6, bbox=dict(facecolor="white", alpha=0.75, edgecolor="none", pad=0.5))
    ax.set_xlim(-0.6, layers - 1 + 0.6)
    ax.set_ylim(-0.02, 1.02)
    ax.axis("off")
    legend = [Line2D([], [], color="tab:red", lw=2, label="weight > 0"),
              Line2D([], [], color="tab:blue", lw=2, label="weight < 0"),
              Line2D([], [], color="grey", lw=0.5, linestyle="--", label="disabled"),
              Line2D([], [], color="black", lw=0.4, alpha=0.3, label="width, opacity: |weight|")]
    ax.legend(handles=legend, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, fontsize=7, frameon=False)
    fitness = "" if genome.fitness is None else f"fitness {genome.fitness:.4g}, "
    title = title or f"{fitness}{genome.num_hidden} hidden, {genome.num_enabled} enabled connections"
    fig.suptitle(textwrap.fill(title, width=int(12 * width)), fontsize=9)
    fig.savefig(path, dpi=120, bbox_inches="tight")  # tight: the labels and the title are never cut off
