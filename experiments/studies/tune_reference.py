"""Tune the gains of the classical reference controller on tuning targets disjoint from every evaluation set.

Grid (docs/reach_design.md §2): natural frequency omega_n in {6, 10, 15, 20} rad/s (Kp = omega_n^2), damping ratio
zeta in {0.7, 1, 1.5} (Kd = 2 zeta omega_n), activation floor in {0, 0.05}; 20 tuning targets
(`experiments.reach_metrics.held_out_targets`, seed 999) reached from rest at the reference posture, 60 steps, MSAP
epsilon 2 mm and 0. Prints one line per setting, sorted by (held success, -median final error).

Run: ``python -m experiments.studies.tune_reference``. The gains are traced, so the loop compiles once.

Result (float32, this arm): at the default epsilon of 2 mm, omega_n = 15, zeta = 0.7, floor 0 (Kp 225,
Kd 21, the design study's choice) is best: 100 % held, median 0.76 mm, p95 1.8 mm, 14.5 steps to 1 cm; at
epsilon 0 it gives 100 % / 0.02 mm (omega_n 20, zeta 1: 100 % / 0.01 mm, but 95 % held at epsilon 2 mm
with zeta 0.7). omega_n = 20 with zeta = 1.5 oscillates (15-25 % held); omega_n = 6 is too slow; an
activation floor of 0.05 (co-contraction) costs accuracy. `experiments.reference.DEFAULT_GAINS` is
omega_n = 15, zeta = 0.7, floor 0.
"""

import itertools

import jaxarm
from experiments import control, reach_metrics, reference


def main():
    p = jaxarm.default_params()
    targets = reach_metrics.held_out_targets(p, 20, seed=999)
    start = jaxarm.rest_state(p)
    rows = []
    for omega_n, zeta, floor in itertools.product((6.0, 10.0, 15.0, 20.0), (0.7, 1.0, 1.5), (0.0, 0.05)):
        gains = reference.Gains(omega_n ** 2, 2.0 * zeta * omega_n, floor, 1e-3)
        pa, aa = reference.reference_controller(p, gains)
        for epsilon_m in (0.002, 0.0):
            traj = control.run_reaches(p, pa, aa, start, targets, 60, epsilon_m)
            summary = reach_metrics.reach_metrics(traj, targets)["summary"]
            extra = reach_metrics.reach_diagnostics(traj, targets)
            rows.append((omega_n, zeta, floor, epsilon_m, summary, extra))
    rows.sort(key=lambda r: (r[3], -r[4]["success_rate"], r[4]["median_error_m"]))
    print("omega_n  zeta  floor  eps_mm  held   median_mm  p95_mm  steps_to_1cm  end_speed_mps")
    for omega_n, zeta, floor, epsilon_m, s, e in rows:
        print(f"{omega_n:7.1f} {zeta:5.2f} {floor:6.2f} {1e3 * epsilon_m:7.1f} {s['success_rate']:5.2f} "
              f"{1e3 * s['median_error_m']:10.3f} {1e3 * s['p95_error_m']:7.2f} {e['median_steps_to_1cm'] or 0:13.1f} "
              f"{e['median_final_speed_mps']:14.5f}")


if __name__ == "__main__":
    main()
