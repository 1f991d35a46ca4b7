"""Forward throughput of whole-population NEAT evaluation, as a fraction of the machine's matmul ceiling.

Useful work = 2 x (enabled connections) x (samples), summed over genomes (one multiply-add per connection
and sample). The ceiling is ``jax.jit(a @ b)`` on float32 square matrices, measured in the same run. Layouts:

- ``levels`` (jaxneat.network): one population-wide GEMM for everything fed by the inputs, then one scan step
  per depth level over gathered rows; the loss is reduced inside each sample chunk (``population_loss``).
- ``dense``: the naive layout, a dense node x node weight matrix per genome and ``depth`` iterations of
  ``h = act(h @ W^T)`` vmapped over genomes (same chunked loss reduction, so only the layout differs).

Populations: minimal genomes (every input and the bias connected to every output) and genomes grown from
them by random add-node / add-connection mutations (this script's own, to ~5-20 hidden nodes).

Run: ``python -m experiments.bench.forward_throughput`` (``--quick`` for a short smoke run). Columns: time per
call (median), useful GFLOP/s, that as a fraction of the matmul ceiling (wall clock), the same per CPU second of
this process (steadier on a shared machine), first-call time (compile), host ``compile_networks`` time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxneat.activations import ACTIVATION_FUNCTIONS, activation_index
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Population
from jaxneat.network import compile_networks, forward, node_depths, population_loss

ACTIVATION = "sigmoid"


def median_seconds(fn, repeats: int) -> tuple[float, float]:
    """Median wall time and median process CPU time (all threads) of ``fn()``, after one warm-up call.

    On a shared machine the CPU time is the steadier of the two: other processes slow the wall clock down
    but do not add to this process's CPU time (apart from cache and memory contention).
    """
    jax.block_until_ready(fn())
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn())
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu)


def matmul_ceiling(sizes=(1024, 2048), repeats=5) -> dict[int, tuple[float, float]]:
    """GFLOP per wall second and per CPU second of jit(a @ b), float32, per matrix size."""
    matmul = jax.jit(lambda a, b: a @ b)
    out = {}
    for n in sizes:
        a = jnp.asarray(np.random.default_rng(0).normal(size=(n, n)), jnp.float32)
        wall, cpu = median_seconds(lambda: matmul(a, a), repeats)
        out[n] = (2 * n ** 3 / wall / 1e9, 2 * n ** 3 / cpu / 1e9)
    return out


# ---- populations -----------------------------------------------------------------------------------------


def grown_population(rng, size, n_in, n_out, hidden_range) -> Population:
    """Minimal genomes (inputs + bias fully connected to outputs) grown by random structural mutations.

    Each genome gets a random target number of hidden nodes in ``hidden_range``; add-node splits a random
    enabled connection (a->b becomes a->new (weight 1) and new->b (old weight), the old one disabled), and
    an add-connection joins a random unconnected pair that keeps the network acyclic (one per add-node).
    Capacities are the next powers of two of the largest genome, as the evolution engine allocates them.
    """
    genomes = [_grown_genome(rng, n_in, n_out, hidden_range) for _ in range(size)]
    node_capacity = 1 << (max(len(kinds) for kinds, _ in genomes) - 1).bit_length()
    conn_capacity = 1 << (max(len(conns) for _, conns in genomes) - 1).bit_length()
    act = activation_index(ACTIVATION)
    n_src = n_in + 1
    pop = Population.empty(size, node_capacity, conn_capacity)
    for p, (kinds, conns) in enumerate(genomes):
        n, c = len(kinds), len(conns)
        pop.node_id[p, :n] = np.arange(n)
        pop.node_kind[p, :n] = kinds
        pop.node_valid[p, :n] = True
        pop.node_activation[p, :n] = act
        pop.node_bias[p, n_src:n] = rng.normal(size=n - n_src)
        pop.node_response[p, :n] = 1.0
        pop.conn_in[p, :c], pop.conn_out[p, :c] = zip(*[(a, b) for a, b, _, _ in conns])
        pop.conn_weight[p, :c] = [w for _, _, w, _ in conns]
        pop.conn_enabled[p, :c] = [e for _, _, _, e in conns]
        pop.conn_valid[p, :c] = True
        pop.conn_innovation[p, :c] = np.arange(c)
    return pop


def _grown_genome(rng, n_in, n_out, hidden_range):
    """(node kinds, [in, out, weight, enabled] connections) of one grown genome; node ids = list indices."""
    n_src = n_in + 1
    n_fixed = n_src + n_out
    kinds = [NODE_INPUT] * n_in + [NODE_BIAS] + [NODE_OUTPUT] * n_out
    conns = [[i, n_src + o, float(rng.normal()), True] for i in range(n_src) for o in range(n_out)]
    succ = {n: {b for a, b, _, _ in conns if a == n} for n in range(n_fixed)}

    def reaches(a, b):
        stack, seen = [a], set()
        while stack:
            n = stack.pop()
            if n == b:
                return True
            if n not in seen:
                seen.add(n)
                stack.extend(succ[n])
        return False

    for _ in range(int(rng.integers(hidden_range[0], hidden_range[1] + 1))):
        enabled = [c for c in conns if c[3]]
        split = enabled[int(rng.integers(len(enabled)))]
        split[3] = False
        new = len(kinds)
        kinds.append(NODE_HIDDEN)
        succ[new] = {split[1]}
        succ[split[0]].add(new)
        conns += [[split[0], new, 1.0, True], [new, split[1], split[2], True]]
        hidden = list(range(n_fixed, len(kinds)))
        for _attempt in range(20):
            a = int(rng.choice(list(range(n_src)) + hidden))
            b = int(rng.choice(hidden + list(range(n_src, n_fixed))))
            if a != b and b not in succ[a] and not reaches(b, a):
                conns.append([a, b, float(rng.normal()), True])
                succ[a].add(b)
                break
    return kinds, conns


def fixed_counts(pop: Population) -> tuple[int, int]:
    """(inputs, outputs) of the genome layout."""
    kinds = pop.node_kind[0][pop.node_valid[0]]
    return int((kinds == NODE_INPUT).sum()), int((kinds == NODE_OUTPUT).sum())


# ---- the naive layout ------------------------------------------------------------------------------------


def dense_layout(pop: Population):
    """Per-genome (N, N) weight matrices in slot order, plus what the iteration needs (host side)."""
    P, N = pop.node_id.shape
    active = pop.conn_valid & pop.conn_enabled
    p_idx, c_idx = np.nonzero(active)
    weights = np.zeros((P, N, N), np.float32)  # [p, out, in]
    weights[p_idx, pop.conn_out[p_idx, c_idx], pop.conn_in[p_idx, c_idx]] = pop.conn_weight[p_idx, c_idx]
    fed = pop.node_valid & np.isin(pop.node_kind, [NODE_HIDDEN, NODE_OUTPUT])
    depth = int(node_depths(pop).max())  # iterations: the deepest network
    n_in, n_out = fixed_counts(pop)
    return dict(weights=jnp.asarray(weights), bias=jnp.asarray(np.where(fed, pop.node_bias, 0)),
                fed=jnp.asarray(fed)), depth, n_in, n_out


def dense_loss(layout, x, y, depth, n_in, n_out, chunk_size):
    """Sum over samples of the squared error of every genome, naive dense layout, chunked like the fast one."""
    fn = ACTIVATION_FUNCTIONS[activation_index(ACTIVATION)]
    S = x.shape[0]
    n = S // chunk_size

    def one_genome(w, bias, fed, x_chunk, y_chunk):
        fixed = jnp.concatenate([x_chunk, jnp.ones((x_chunk.shape[0], 1))], axis=1)
        h = jnp.zeros((x_chunk.shape[0], w.shape[0])).at[:, :n_in + 1].set(fixed)

        def step(h, _):
            return jnp.where(fed, fn(h @ w.T + bias), h), None

        h, _ = jax.lax.scan(step, h, None, length=depth)
        return jnp.sum(jnp.square(h[:, n_in + 1:n_in + 1 + n_out] - y_chunk))

    def body(total, chunk):
        x_chunk, y_chunk = chunk
        return total + jax.vmap(one_genome, (0, 0, 0, None, None))(
            layout["weights"], layout["bias"], layout["fed"], x_chunk, y_chunk), None

    chunks = (x[:n * chunk_size].reshape(n, chunk_size, -1), y[:n * chunk_size].reshape(n, chunk_size, -1))
    total, _ = jax.lax.scan(body, jnp.zeros(layout["weights"].shape[0]), chunks)
    return total


# ---- the benchmark ---------------------------------------------------------------------------------------


def squared_error(prediction, target):
    return jnp.sum(jnp.square(prediction - target))


def run_case(name, pop, sample_counts, dense_samples, repeats, chunk, ceiling, rng, activations=(ACTIVATION,),
             vmapped_forward=False):
    """Table rows for one population: the levels layout (``population_loss``) at each sample count, then
    (if ``dense_samples``) the naive dense layout and (if ``vmapped_forward``) ``vmap(forward)``."""
    n_in, n_out = fixed_counts(pop)
    enabled = int((pop.conn_valid & pop.conn_enabled).sum())
    hidden = float((pop.node_valid & (pop.node_kind == NODE_HIDDEN)).sum(1).mean())
    start = time.perf_counter()
    nets = jax.block_until_ready(compile_networks(pop, activations=activations))
    host_s = time.perf_counter() - start
    rows = []

    def timed_row(layout, S, call):
        start = time.perf_counter()
        jax.block_until_ready(call())
        compile_s = time.perf_counter() - start
        wall, cpu = median_seconds(call, repeats)
        useful = 2.0 * enabled * S / 1e9
        rows.append(dict(case=name, layout=layout, P=pop.size, S=S, io=f"{n_in}->{n_out}", hidden=hidden,
                         conns=enabled / pop.size, seconds=wall, gflops=useful / wall,
                         ceiling=useful / wall / ceiling[0], cpu_ceiling=useful / cpu / ceiling[1],
                         compile_s=compile_s, host_s=host_s))

    def data(S):
        return (jnp.asarray(rng.uniform(-1, 1, size=(S, n_in)), jnp.float32),
                jnp.asarray(rng.uniform(0, 1, size=(S, n_out)), jnp.float32))

    for S in sample_counts:
        x, y = data(S)
        timed_row(f"levels ({len(nets.activations)} act)", S,
                  lambda: population_loss(nets, x, y, squared_error, chunk_size=chunk))
    if dense_samples:
        x, y = data(dense_samples)
        layout, depth, _, _ = dense_layout(pop)
        dense = jax.jit(dense_loss, static_argnums=(3, 4, 5, 6))
        timed_row(f"dense N={pop.node_capacity} x{depth}", dense_samples,
                  lambda: dense(layout, x, y, depth, n_in, n_out, min(chunk, dense_samples)))
    if vmapped_forward:
        x, y = data(sample_counts[0])
        outputs = jax.vmap(forward, (0, None))
        loss = jax.jit(lambda nets, x, y: jnp.sum(jnp.square(outputs(nets, x) - y), (1, 2)))
        timed_row("vmap(forward)", sample_counts[0], lambda: loss(nets, x, y))
    return rows


def print_table(rows):
    header = (f"{'case':15s} {'layout':19s} {'P':>5s} {'S':>6s} {'I->O':>6s} {'hid':>5s} {'conns':>6s} "
              f"{'time/call':>11s} {'GFLOP/s':>8s} {'ceiling':>8s} {'cpu':>7s} {'jit s':>6s} {'host s':>6s}")
    print(header)
    print("-" * len(header))
    for r in rows:
        t = r["seconds"]
        time_text = f"{t * 1e3:8.1f} ms" if t >= 1e-3 else f"{t * 1e6:8.0f} us"
        print(f"{r['case']:15s} {r['layout']:19s} {r['P']:5d} {r['S']:6d} {r['io']:>6s} {r['hidden']:5.1f} "
              f"{r['conns']:6.1f} {time_text:>11s} {r['gflops']:8.2f} {100 * r['ceiling']:7.2f}% "
              f"{100 * r['cpu_ceiling']:6.2f}% {r['compile_s']:6.2f} {r['host_s']:6.3f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small shapes and few repeats (smoke run)")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per row (median reported)")
    parser.add_argument("--chunk", type=int, default=256, help="samples per chunk of population_loss")
    parser.add_argument("--dense-samples", type=int, default=1024,
                        help="samples for the naive layout (and a same-shape levels row), which is slow")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    load_before = os.getloadavg()
    pop_big, samples = (200, 2048) if args.quick else (1000, 19683)
    repeats = 2 if args.quick else args.repeats

    ceilings = matmul_ceiling((1024, 2048), repeats=3 if args.quick else 7)
    ceiling = tuple(max(c[i] for c in ceilings.values()) for i in (0, 1))
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} CPUs; "
          f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}")
    print("matmul ceiling (jit(a @ b), float32): "
          + ", ".join(f"{n}^2 {w:.1f} GFLOP/s ({c:.1f} per CPU-s)" for n, (w, c) in ceilings.items())
          + f"; using {ceiling[0]:.1f} GFLOP/s and {ceiling[1]:.1f} GFLOP per CPU-s")

    rows = []
    regression = dict(n_in=21, n_out=9)
    same_shape = min(args.dense_samples, samples)
    for name, hidden in (("regression min", (0, 0)), ("regression 5-20", (5, 20))):
        pop = grown_population(rng, pop_big, hidden_range=hidden, **regression)
        rows += run_case(name, pop, (samples, same_shape), same_shape, repeats, args.chunk, ceiling, rng)
        if hidden != (0, 0):  # the default activation table (all functions) instead of the one used
            rows += run_case(name, pop, (samples,), 0, repeats, args.chunk, ceiling, rng, activations=None)
    for size in (150, 1000):
        for name, hidden in (("xor min", (0, 0)), ("xor 1-5", (1, 5))):
            pop = grown_population(rng, size, 2, 1, hidden)
            rows += run_case(name, pop, (4,), 4, repeats * 20, args.chunk, ceiling, rng, vmapped_forward=True)
    print_table(rows)
    load_after = os.getloadavg()
    print(f"load average after: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f} (the machine is "
          "shared: compare rows of one run, as ratios).\nceiling = useful GFLOP/s / matmul GFLOP/s (wall "
          "clock); cpu = the same per CPU second of this process")


if __name__ == "__main__":
    main()
