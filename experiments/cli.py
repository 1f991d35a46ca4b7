"""Command line of the project: `python -m experiments SUBCOMMAND ...`.

Each subcommand is one `add_<name>(subparsers)` function that defines its arguments and sets `run` to the
function executing it; `main` dispatches. Subcommands: arm-demo.
"""

import argparse
import pathlib
import sys


def arm_demo(args):
    """Draw the arm and its muscles at a few postures, hand tracks of a short rollout, and the muscle curves."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxarm
    from jaxarm import plot

    out = pathlib.Path(args.out)
    p = jaxarm.default_params()
    background = 0.1  # co-contraction under every pattern: it keeps the arm off its stops
    patterns = {
        "shoulder flexor (1) at 0.4": {0: 0.4},
        "elbow flexors (3, 5) at 0.3": {2: 0.3, 4: 0.3},
        "elbow-wrist flexor (9) at 0.4": {8: 0.4},
        "extensors (2, 4, 6, 8) at 0.3": {1: 0.3, 3: 0.3, 5: 0.3, 7: 0.3},
        "all at 0.2 (co-contraction)": {i: 0.2 for i in range(9)},
    }
    excitations = np.full((len(patterns), 9), background, np.float32)
    for row, pattern in enumerate(patterns.values()):
        for muscle, level in pattern.items():
            excitations[row, muscle] = level
    seconds = 2.0
    steps = int(round(seconds / float(p.control_interval_s)))
    start = jaxarm.rest_state(p)
    simulate = jax.jit(jax.vmap(lambda e: jaxarm.rollout(p, start, jnp.tile(e, (steps, 1)))))
    tracks = simulate(jnp.asarray(excitations))
    thetas = np.concatenate([np.broadcast_to(np.asarray(start.theta), (len(patterns), 1, 3)),
                             np.asarray(tracks.theta)], axis=1)

    lower, upper = (np.asarray(x) for x in jaxarm.joint_limits(p))
    postures = np.stack([np.asarray(p.reference_posture_rad), lower + 0.15 * (upper - lower),
                         lower + 0.85 * (upper - lower), thetas[-1, -1]])
    activations = np.stack([np.zeros(9), np.zeros(9), np.zeros(9), np.asarray(tracks.activation[-1, -1])])
    titles = ["reference posture", "near the lower joint limits", "near the upper joint limits",
              f"after {seconds:.0f} s of co-contraction 0.2"]
    paths = [
        plot.plot_postures(p, postures, out / "postures.png", activations, titles),
        plot.plot_endpoint_tracks(p, list(thetas), out / "endpoint_tracks.png",
                                  labels=[f"{name}, others {background}" for name in patterns]),
        plot.plot_muscle_curves(out / "muscle_curves.png"),
    ]
    for path in paths:
        print(path)
    return 0


def add_arm_demo(subparsers):
    parser = subparsers.add_parser("arm-demo", help="draw the arm, a short rollout and the muscle curves (PNG)",
                                   description=arm_demo.__doc__)
    parser.add_argument("--out", default="runs/arm-demo", help="folder for the PNG files (default: runs/arm-demo)")
    parser.set_defaults(run=arm_demo)


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m experiments", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    add_arm_demo(subparsers)
    return parser


def main(argv=None):
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    return args.run(args)
