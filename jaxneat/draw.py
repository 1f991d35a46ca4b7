"""Drawing a genome's network with matplotlib: inputs (and the bias node) on the left, hidden nodes in
layers by depth (longest path from the inputs; shortest path for a recurrent genome with cycles), outputs
on the right. Enabled connections are solid,
disabled ones dashed; line width grows with |weight|; positive weights are red, negative blue."""

from __future__ import annotations

import numpy as np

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
    """Write a PNG of ``genome``'s network to ``path``."""
    from matplotlib.figure import Figure  # no pyplot: no global backend or figure state

    positions = layout(genome)
    node_names = node_names or {}
    fig = Figure(figsize=(2.0 + 1.6 * (max(x for x, _ in positions.values()) + 1), 4.5))
    ax = fig.subplots()
    largest = float(np.max(np.abs(genome.conn_weight), initial=1e-9)) or 1.0
    for a, b, w, enabled in zip(genome.conn_in, genome.conn_out, genome.conn_weight, genome.conn_enabled):
        (x0, y0), (x1, y1) = positions[int(a)], positions[int(b)]
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                    arrowprops=dict(arrowstyle="-|>", color="tab:red" if w > 0 else "tab:blue",
                                    lw=0.5 + 3.5 * abs(float(w)) / largest, linestyle="-" if enabled else "--",
                                    alpha=0.85 if enabled else 0.4, shrinkA=9, shrinkB=9))
    colours = {NODE_INPUT: "#cfe8cf", NODE_BIAS: "#e8e8e8", NODE_HIDDEN: "#fff2c2", NODE_OUTPUT: "#cfdcf0"}
    for n, kind, act in zip(genome.node_id, genome.node_kind, genome.node_activation):
        x, y = positions[int(n)]
        ax.scatter([x], [y], s=600, color=colours[int(kind)], edgecolor="black", zorder=3)
        label = node_names.get(int(n), "1" if kind == NODE_BIAS else str(int(n)))
        ax.text(x, y, label, ha="center", va="center", fontsize=8, zorder=4)
        if kind in (NODE_HIDDEN, NODE_OUTPUT):
            ax.text(x, y - 0.06, ACTIVATION_NAMES[int(act)], ha="center", va="top", fontsize=6, zorder=4)
    ax.set_xlim(-0.5, max(x for x, _ in positions.values()) + 0.5)
    ax.set_ylim(-0.1, 1.1)
    ax.axis("off")
    fitness = "" if genome.fitness is None else f"fitness {genome.fitness:.4g}, "
    ax.set_title(title or f"{fitness}{genome.num_hidden} hidden, {genome.num_enabled} enabled connections "
                          "(dashed: disabled; red +, blue -)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
