"""Settings of the working Angle-Activation controller's closed-loop training, over seeds: speciation, the
reach set, the population size.

The working controller's genomes carry ~170 connections with small weights (initial stdev 0.1), so two of
them differ by a compatibility distance of about 0.1 (c3 x the mean weight difference; excess and disjoint
genes are divided by the ~170 genes). The dynamic threshold (target 8 species) steps by 0.3 and stops at a
floor of 0.3 (the values of Stanley's reference code), so it never gets below the distances and the whole
population stays one species: NEAT's protection of new structure is off. This study trains the controller
with each variant (the threshold schedule, the paper's larger closed-loop reach set, a larger population) on
every seed (the `quick` config, or any config given) and prints, per variant, held % and median error of the
working pair on the held-out targets, with the mean and 95 % interval over seeds, and the species count of
the last generations.

    python -m experiments.studies.aa_training --seeds 10 11 12 [--variants 0 1] [--config quick] [--out DIR]

Every run is `python -m experiments run CONFIG --seed S --set ...` in a fresh process, in its own folder
under `--out` (an existing complete run is read, not rerun).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np

from experiments.stats import mean_ci

AA = "controllers.angle_activation_working.neat"
VARIANTS = {
    "floor 0.3 (before)": {f"{AA}.compatibility_threshold_min": 0.3, f"{AA}.compatibility_threshold_step": 0.3},
    "floor 0.02, step 0.02": {f"{AA}.compatibility_threshold_min": 0.02,
                              f"{AA}.compatibility_threshold_step": 0.02, f"{AA}.compatibility_threshold": 0.3},
    "8 + 16 reaches": {"datasets.closed_loop_reaches.n_long": 8, "datasets.closed_loop_reaches.n_short": 16},
    "population 150": {f"{AA}.pop_size": 150},
}
PAIRS = ("neat_pa+neat_aa_working", "dls+neat_aa_working")


def run_one(config: str, seed: int, overrides: dict, folder: pathlib.Path) -> dict:
    metrics = folder / "metrics.json"
    if not (metrics.exists() and json.loads(metrics.read_text()).get("complete")):
        command = [sys.executable, "-m", "experiments", "run", config, "--seed", str(seed), "--out", str(folder)]
        command += [arg for key, value in overrides.items() for arg in ("--set", f"{key}={value}")]
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        print(f"  {folder.name}: {time.perf_counter() - start:.0f} s (load {os.getloadavg()[0]:.1f})", flush=True)
    return json.loads(metrics.read_text())


def species_of_last(folder: pathlib.Path, generations: int = 10) -> float:
    history = json.loads((folder / "controllers" / "angle_activation_working.history.json").read_text())
    return float(np.mean([row["num_species"] for row in history[-generations:]]))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12])
    parser.add_argument("--config", default="quick")
    parser.add_argument("--variants", type=int, nargs="+", default=list(range(len(VARIANTS))),
                        help=f"indices into {list(VARIANTS)}")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/aa_training"))
    args = parser.parse_args(argv)

    rows = []
    chosen = [(v, name, overrides) for v, (name, overrides) in enumerate(VARIANTS.items()) if v in args.variants]
    for v, name, overrides in chosen:
        for seed in args.seeds:
            folder = args.out / f"variant{v}_seed{seed}"
            metrics = run_one(args.config, seed, overrides, folder)
            reach = {pair: metrics["reach"][pair]["summary"] for pair in PAIRS}
            rows.append((name, seed, reach, species_of_last(folder)))

    print(f"\n{args.config}, seeds {args.seeds}: held % / median mm on the held-out targets, species over the "
          "last 10 generations")
    print(f"{'variant':<24}{'seed':>5}" + "".join(f"{pair:>28}" for pair in PAIRS) + f"{'species':>9}")
    for name, seed, reach, species in rows:
        cells = "".join(f"{100 * r['success_rate']:>19.1f} / {1e3 * r['median_error_m']:>5.2f}" for r in reach.values())
        print(f"{name:<24}{seed:>5}{cells}{species:>9.1f}")
    for _, name, _ in chosen:
        mine = [r for r in rows if r[0] == name]
        cells = ""
        for pair in PAIRS:
            held = mean_ci([100 * r[2][pair]["success_rate"] for r in mine])
            median = mean_ci([1e3 * r[2][pair]["median_error_m"] for r in mine])
            cells += f"{held['mean']:>13.1f} ± {held['ci']:4.1f} / {median['mean']:5.2f}"
        print(f"{name + ' mean ± 95 % CI':<29}{cells}")


if __name__ == "__main__":
    main()
