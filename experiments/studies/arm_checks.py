"""The measured figures of docs/arm_model.md §2, §4 and §5, from the project's own `jaxarm` (float64).

Prints: the reference posture's derived quantities (§4: l_MT, tendon offsets, F_max, moment arms, mass
matrix, hand position, isometric strength); moment arms and lengths over the range of motion (§2); one
muscle at full excitation from rest (§5.1); the excitation that rotates a joint by 5 deg in one control
interval (§5.2); integrator errors against RK4 at 0.1 ms (§5.3); eigenvalues of the linearised dynamics at
the reference posture with frozen activations, at the default operating point and with the fibres at l_opt
(§5.4).

Run: ``python -m experiments.studies.arm_checks`` (4.5 min wall on the shared 2-core machine at load 10-12).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from jaxarm.muscles import spanned_joints


def _degrees(x):
    return np.degrees(np.asarray(x))


def reference_quantities(p):
    theta = p.reference_posture_rad
    arms = np.asarray(jaxarm.moment_arms(p, theta))
    print("§4  l_MT(theta_ref) m:", np.round(np.asarray(jaxarm.muscle_lengths(p, theta)), 3))
    print("§4  tendon offset l_TS m:", np.round(np.asarray(p.tendon_slack_length_m), 3))
    print("§4  F_max N:", np.round(np.asarray(p.max_isometric_force_n), 0))
    print("§4  moment arms at theta_ref, cm (rows muscles 1-9, columns shoulder/elbow/wrist):")
    print(np.round(100 * arms, 2))
    print("§4  mass matrix at theta_ref kg m^2:", np.round(np.asarray(jaxarm.mass_matrix(p, theta)), 4).tolist())
    print("§4  hand at theta_ref m:", np.round(np.asarray(jaxarm.endpoint(p, theta)), 3))
    gain = np.asarray(jaxarm.active_force_gain(p, theta, jnp.zeros(3)))
    torques = arms * gain[:, None]
    print("§4  peak isometric torque at theta_ref N m (flexion / extension):",
          [(round(float(torques[:, j].clip(0).sum()), 1), round(float(-torques[:, j].clip(max=0).sum()), 1))
           for j in range(3)])


def range_of_motion(p):
    """Moment arms and lengths on a 21^3 grid over the range of motion."""
    axes = [np.linspace(lo, hi, 21) for lo, hi in zip(np.asarray(p.joint_lower_rad), np.asarray(p.joint_upper_rad))]
    grid = jnp.asarray(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
    arms = np.asarray(jax.jit(jax.vmap(lambda t: jaxarm.moment_arms(p, t)))(grid))
    lengths = np.asarray(jax.jit(jax.vmap(lambda t: jaxarm.muscle_lengths(p, t)))(grid))
    print(f"§2  over the range of motion: l_MT {100 * lengths.min():.0f}-{100 * lengths.max():.0f} cm; muscle 6 "
          f"flexes the elbow at {100 * (arms[:, 5, 1] > 0).mean():.1f} % of the grid (r <= "
          f"{100 * arms[:, 5, 1].max():.2f} cm)")
    r1 = [100 * float(jaxarm.moment_arms(p, jnp.radians(jnp.array([t, 80.0, 50.0])))[0, 0]) for t in (10.0, 150.0)]
    print(f"§2  r of muscle 1 at theta_1 = 10 / 150 deg: {r1[0]:.2f} / {r1[1]:.2f} cm")


def single_muscles(p):
    print("§5.1 one muscle at e = 1 from rest at theta_ref: dtheta deg (shoulder/elbow/wrist) at 20/50/100 ms; "
          "first ms with |dtheta| >= 5 deg on a joint it spans")
    spans = spanned_joints(p)

    @jax.jit
    def track(excitation):
        def one(state, _):
            new = jaxarm.step(p, state, excitation)
            return new, new.theta
        return jax.lax.scan(one, jaxarm.rest_state(p), None, length=100)[1]

    for muscle in range(9):
        moved = _degrees(track(jnp.zeros(9).at[muscle].set(1.0)) - p.reference_posture_rad)
        cells = " | ".join("/".join(f"{v:+.1f}" for v in moved[t - 1]) for t in (20, 50, 100))
        reached = [f"{'sew'[j]} {int(np.argmax(np.abs(moved[:, j]) >= 5.0)) + 1} ms"
                   for j in np.flatnonzero(spans[muscle]) if (np.abs(moved[:, j]) >= 5.0).any()]
        print(f"  {muscle + 1} {jaxarm.MUSCLE_NAMES[muscle]:24s} {cells} | {', '.join(reached) or 'never'}")


def five_degree_excitations(p):
    print("§5.2 excitation of one muscle for a 5 deg rotation (largest joint) in one interval from rest, a = 0 "
          "(>1: the largest rotation at e = 1, deg)")
    rest = jaxarm.rest_state(p)
    for interval_ms in (10, 20, 50, 100):
        @jax.jit
        def rotation(excitation, steps=interval_ms):
            state = jax.lax.fori_loop(0, steps, lambda _, s: jaxarm.step(p, s, excitation), rest)
            return jnp.max(jnp.abs(state.theta - rest.theta))

        cells = []
        for muscle in range(9):
            unit = jnp.zeros(9).at[muscle].set(1.0)
            full = float(_degrees(rotation(unit)))
            if full < 5.0:
                cells.append(f">1 ({full:.1f})")
                continue
            low, high = 0.0, 1.0
            for _ in range(20):
                mid = 0.5 * (low + high)
                low, high = (low, mid) if float(_degrees(rotation(mid * unit))) >= 5.0 else (mid, high)
            cells.append(f"{high:.2f}")
        print(f"  {interval_ms:3d} ms: " + "  ".join(cells))


def integrator_errors(p):
    print("§5.3 max |theta error| deg over 200 ms (sampled every 10 ms) against RK4 at 0.1 ms")
    rk4 = jaxarm.default_params(jnp.float64, integrator="rk4")

    def every_10_ms(params, excitation, dt_ms):
        stride = round(10 / dt_ms)

        def one(state, _):
            new = jax.lax.fori_loop(0, stride, lambda _, s: jaxarm.step(params, s, excitation, dt_ms * 1e-3), state)
            return new, new.theta

        return np.asarray(jax.jit(lambda: jax.lax.scan(one, jaxarm.rest_state(params), None, length=20)[1])())

    cases = {"wrist flexor e=1": jnp.zeros(9).at[6].set(1.0), "elbow flexor e=1": jnp.zeros(9).at[2].set(1.0),
             "all 9 e=1": jnp.ones(9)}
    for name, excitation in cases.items():
        reference = every_10_ms(rk4, excitation, 0.1)
        cells = []
        for label, params in (("semi-implicit Euler", p), ("RK4", rk4)):
            errors = []
            for dt_ms in (1, 2, 5, 10):
                gap = float(_degrees(np.abs(every_10_ms(params, excitation, dt_ms) - reference).max()))
                errors.append(f"{gap:.2g}" if math.isfinite(gap) and gap < 1e3 else "diverges")
            cells.append(f"{label} 1/2/5/10 ms: {' / '.join(errors)}")
        print(f"  {name:18s} " + " | ".join(cells))


def eigenvalues(p, label):
    theta = p.reference_posture_rad

    def rate(activation):
        def f(x):
            d = jaxarm.state_derivative(p, jaxarm.ArmState(x[:3], x[3:], activation), activation)
            return jnp.concatenate([d.theta, d.omega])
        return f

    for level in (0.0, 0.2, 1.0):
        activation = jnp.full(9, level)
        jac = jax.jacfwd(rate(activation))(jnp.concatenate([theta, jnp.zeros(3)]))
        values = np.sort_complex(np.linalg.eigvals(np.asarray(jac)))
        print(f"§5.4 {label}, a = {level}: " + ", ".join(f"{v.real:.1f}{v.imag:+.1f}j" if abs(v.imag) > 1e-9
                                                       else f"{v.real:.1f}" for v in values))


def main():
    jax.config.update("jax_enable_x64", True)
    p = jaxarm.default_params(jnp.float64)
    print(f"f_L(0.9) = {float(jaxarm.force_length(0.9)):.4f}, f_L(0.65) = {float(jaxarm.force_length(0.65)):.3f}, "
          f"f_L(1.35) = {float(jaxarm.force_length(1.35)):.3f}, f_V(-1/0/1) = "
          + "/".join(f"{float(jaxarm.force_velocity(v)):.3f}" for v in (-1.0, 0.0, 1.0))
          + f", f_V'(0) = {float(jax.grad(jaxarm.force_velocity)(0.0)):.3f}, "
          f"f_PE(1.6) = {float(jaxarm.passive_force(1.6)):.3f}, "
          f"control interval {float(p.control_interval_s) * 1e3:.0f} ms")
    reference_quantities(p)
    range_of_motion(p)
    single_muscles(p)
    five_degree_excitations(p)
    integrator_errors(p)
    eigenvalues(p, "fibres at 0.9 l_opt (default)")
    eigenvalues(jaxarm.default_params(jnp.float64, reference_fiber_length=1.0), "fibres at l_opt")


if __name__ == "__main__":
    main()
