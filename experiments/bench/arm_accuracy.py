"""Accuracy and stability of jaxarm's integrators against a fine reference (docs/arm_model.md §5.3).

200 ms from rest at the reference posture with one excitation held, in float64, compared every 10 ms with
RK4 at 0.1 ms; an entry is the largest |theta error| in degrees over the 20 samples, "diverges" where the run
becomes NaN or leaves |theta| < 10 rad. Cases: the wrist flexor and the elbow flexor at full excitation
(both drive their joint into a stop), and all nine muscles at full excitation (co-contraction).

    python -m experiments.bench.arm_accuracy
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm

SAMPLE_S, SAMPLES = 0.01, 20
STEPS_S = (1e-3, 2e-3, 5e-3, 1e-2)
REFERENCE_DT_S = 1e-4


@functools.partial(jax.jit, static_argnums=(4,))
def integrate(p, state, excitation, dt, n):
    return jax.lax.fori_loop(0, n, lambda _, current: jaxarm.step(p, current, excitation, dt), state)


def track(p, excitation, dt):
    """theta (SAMPLES, 3) every SAMPLE_S from rest, None if the run diverges."""
    state, thetas = jaxarm.rest_state(p), []
    for _ in range(SAMPLES):
        state = integrate(p, state, excitation, dt, round(SAMPLE_S / dt))
        theta = np.asarray(state.theta)
        if not np.all(np.isfinite(theta)) or np.abs(theta).max() > 10.0:
            return None
        thetas.append(theta)
    return np.array(thetas)


def main() -> None:
    jax.config.update("jax_enable_x64", True)
    integrators = {name: jaxarm.default_params(jnp.float64, integrator=name) for name in jaxarm.INTEGRATORS}
    cases = {f"{jaxarm.MUSCLE_NAMES[6]} e = 1": jnp.zeros(9).at[6].set(1.0),
             f"{jaxarm.MUSCLE_NAMES[2]} e = 1": jnp.zeros(9).at[2].set(1.0),
             "all nine at e = 1": jnp.ones(9)}
    steps_ms = " / ".join(f"{1e3 * dt:g}" for dt in STEPS_S)
    print(f"largest |theta error| (deg) over {SAMPLES * SAMPLE_S * 1e3:g} ms against RK4 at "
          f"{1e3 * REFERENCE_DT_S:g} ms, dt = {steps_ms} ms\n")
    print("| case | " + " | ".join(integrators) + " |")
    print("|---|" + "---|" * len(integrators))
    for name, excitation in cases.items():
        reference = track(integrators["rk4"], excitation, REFERENCE_DT_S)
        cells = []
        for p in integrators.values():
            runs = [track(p, excitation, dt) for dt in STEPS_S]
            cells.append(" / ".join("diverges" if run is None else f"{np.degrees(np.abs(run - reference).max()):.2g}"
                                    for run in runs))
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
