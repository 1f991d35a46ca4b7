"""Seconds per call of the Angle-Activation controller's closed-loop fitness (`experiments.tasks.ClosedLoopTask`):
a NEAT population of working Angle-Activation nets (`jax.vmap(jaxneat.forward)` inside the MSAP loop, with
the DLS Position-Angle stage) reaching the closed-loop training reaches, as one training generation does.

    python -m experiments.bench.closed_loop [--pop 100] [--reaches 6 10] [--steps 30] [--repeats 3]

Like the command line, it asks JAX for one CPU device per core (`experiments.cpu_devices`; JAX_NUM_CPU_DEVICES
chooses another number) and times the fitness twice in the same run: on one device, and with the population
split over all devices (`experiments.control.run_reaches_population`), as training does.

The population is grown by `--grow` generations of random fitness (hidden nodes and extra connections, as
after some training). Prints the first call (compiles included) and the median of `--repeats` further calls
for each, the networks' depth in use against the depth capacity, the fitness sum (to compare builds: the
same population gives the same sum on the same devices) and the load average before and after.
"""

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments import cpu_devices, datasets, reference, tasks
from jaxneat import NEAT


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pop", type=int, default=100)
    parser.add_argument("--reaches", type=int, nargs=2, default=(6, 10), metavar=("LONG", "SHORT"),
                        help="closed-loop reaches: long ones and short final approaches (quick's 6 and 10)")
    parser.add_argument("--steps", type=int, default=30, help="control steps per reach (quick's 30)")
    parser.add_argument("--grow", type=int, default=10, help="generations of random fitness before timing")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    cpu_devices.configure()
    load_before = os.getloadavg()[0]

    p = jaxarm.default_params(jnp.float32)
    features = tasks.aa_features(p)
    neat = NEAT(tasks.aa_neat_config(features, pop_size=args.pop))
    state, rng = neat.init(0), np.random.default_rng(0)
    for _ in range(args.grow):
        state, _ = neat.tell(state, rng.uniform(size=args.pop))
    nets = neat.networks(state)
    reaches = datasets.closed_loop_reaches(p, n_long=args.reaches[0], n_short=args.reaches[1], seed=3)
    print(f"closed-loop fitness, pop {args.pop}, {reaches.size} reaches x {args.steps} steps; "
          f"depth in use {int(np.max(nets.depth))} of capacity {nets.sizes.depth_capacity}, "
          f"{nets.conn_weight.shape[1]} connection slots")
    print(f"{'devices':>7} {'first call s':>13} {'median s':>9} {'fitness sum':>20}")
    medians = []
    for devices in dict.fromkeys([tuple(jax.local_devices()[:1]), tuple(jax.local_devices())]):
        task = tasks.ClosedLoopTask.from_dataset(p, reference.dls_policy(p), features, reaches, steps=args.steps,
                                                 hold_steps=min(10, args.steps), devices=devices)
        start = time.perf_counter()
        fitness = task(nets)
        first = time.perf_counter() - start
        seconds = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            task(nets)
            seconds.append(time.perf_counter() - start)
        medians.append(np.median(seconds))
        print(f"{len(devices):>7} {first:>13.2f} {medians[-1]:>9.3f} {float(np.sum(fitness))!r:>20}")
    if len(medians) == 2:
        print(f"split over {len(jax.local_devices())} devices: {medians[0] / medians[1]:.2f}x one device")
    print(f"load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after (machine shared)")


if __name__ == "__main__":
    main()
