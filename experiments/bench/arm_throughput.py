"""Physics steps per second of the jaxarm arm against batch size, float32 and float64, side by side with
MuJoCo's multi-threaded `rollout` on an equivalent 3-link, 9-muscle MJCF model written by this script.

    python -m experiments.bench.arm_throughput [--batches 1,16,256,1024,4096,16384] [--repeats 5]

jaxarm: `jit(vmap(rollout))` of semi-implicit Euler steps at 1 ms, 50 per control step, each arm from its
own random posture with its own random excitation; compile time excluded, median of `--repeats` calls.
MuJoCo: the same geometry, inertia, joint damping, limits and muscle forces (MuJoCo's own muscle curves),
Euler at 1 ms, `mujoco.rollout.rollout` with `--threads` MjData (default 2). A "step" is one physics step of
one arm. The machine's load average is printed before and after, since the cores may be shared.
"""

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm

MAX_STEPS_PER_ARM = 20_000  # physics steps of one arm per timed call (small batches)


def jaxarm_steps_per_second(dtype, batch, repeats, physics_steps_per_call):
    p = jaxarm.default_params(dtype)
    control_steps = min(max(1, round(physics_steps_per_call / (batch * p.substeps))), MAX_STEPS_PER_ARM // 50)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    _, postures = jaxarm.sample_workspace(p, keys[0], batch)
    states = jax.vmap(lambda theta: jaxarm.rest_state(p, theta))(postures)
    excitations = 0.3 * jax.random.uniform(keys[1], (batch, control_steps, 9), dtype)
    run = jax.jit(jax.vmap(lambda state, e: jaxarm.rollout(p, state, e)))
    compiled = run.lower(states, excitations).compile()
    jax.block_until_ready(compiled(states, excitations))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(states, excitations))
        times.append(time.perf_counter() - start)
    return batch * control_steps * p.substeps / np.median(times)


def mjcf(p):
    """An MJCF of the arm: hinge joints about z in a plane without gravity, link inertia about the centre of
    mass, spatial tendons between the attachment sites of jaxarm, MuJoCo muscles with jaxarm's F_max."""
    lengths, com, mass, inertia = (np.asarray(x, np.float64) for x in (
        p.link_lengths_m, p.com_distances_m, p.link_masses_kg, p.link_inertias_kgm2))
    lower, upper = np.degrees(np.asarray(p.joint_lower_rad)), np.degrees(np.asarray(p.joint_upper_rad))
    origins, insertions = np.asarray(p.origin_points_m), np.asarray(p.insertion_points_m)
    grid = np.stack(np.meshgrid(*[np.linspace(a, b, 9) for a, b in zip(p.joint_lower_rad, p.joint_upper_rad)]),
                    -1).reshape(-1, 3)
    path_lengths = np.asarray(jax.vmap(lambda t: jaxarm.muscle_lengths(p, t))(jnp.asarray(grid, p.dtype)))
    sites = {b: [] for b in range(4)}
    for i in range(9):
        sites[p.origin_bodies[i]].append(f'<site name="o{i}" pos="{origins[i, 0]} {origins[i, 1]} 0"/>')
        sites[p.insertion_bodies[i]].append(f'<site name="i{i}" pos="{insertions[i, 0]} {insertions[i, 1]} 0"/>')

    def link(k, inner):
        position = "0 0 0" if k == 0 else f"{lengths[k - 1]} 0 0"
        diagonal = f"{inertia[k]} {inertia[k]} {inertia[k]}"  # only the z entry matters in the plane
        return (f'<body name="link{k}" pos="{position}">'
                f'<joint name="j{k}" type="hinge" axis="0 0 1" range="{lower[k]} {upper[k]}" limited="true"/>'
                f'<inertial pos="{com[k]} 0 0" mass="{mass[k]}" diaginertia="{diagonal}"/>'
                f'<geom type="capsule" fromto="0 0 0 {lengths[k]} 0 0" size="0.02" contype="0" conaffinity="0"/>'
                + "".join(sites[k + 1]) + inner + "</body>")

    tendons = "".join(f'<spatial name="t{i}"><site site="o{i}"/><site site="i{i}"/></spatial>' for i in range(9))
    muscles = "".join(
        f'<muscle tendon="t{i}" force="{float(p.max_isometric_force_n[i])}" timeconst="0.01 0.04" '
        f'lengthrange="{path_lengths[:, i].min()} {path_lengths[:, i].max()}"/>' for i in range(9))
    damping = float(p.joint_damping_nms_per_rad[0])
    return (f'<mujoco model="jaxarm"><option timestep="0.001" gravity="0 0 0" integrator="Euler"/>'
            f'<default><joint damping="{damping}"/></default>'
            f'<worldbody>{"".join(sites[0])}{link(0, link(1, link(2, "")))}</worldbody>'
            f'<tendon>{tendons}</tendon><actuator>{muscles}</actuator></mujoco>')


def mujoco_steps_per_second(mujoco, batch, repeats, physics_steps_per_call, threads):
    from mujoco import rollout  # optional (the bench extra): imported only here

    p = jaxarm.default_params()
    model = mujoco.MjModel.from_xml_string(mjcf(p))
    data = [mujoco.MjData(model) for _ in range(threads)]
    nstep = min(max(1, round(physics_steps_per_call / batch)), MAX_STEPS_PER_ARM)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    rng = np.random.default_rng(0)
    _, postures = jaxarm.sample_workspace(p, jax.random.PRNGKey(0), batch)
    initial = np.empty((batch, mujoco.mj_stateSize(model, spec)))
    for k, theta in enumerate(np.asarray(postures, np.float64)):
        data[0].qpos[:] = theta
        data[0].qvel[:] = 0.0
        data[0].act[:] = 0.0
        mujoco.mj_forward(model, data[0])
        mujoco.mj_getState(model, data[0], initial[k], spec)
    # one excitation per arm and 50-step control interval, as for jaxarm
    control = np.repeat(0.3 * rng.random((batch, -(-nstep // 50), 9)), 50, axis=1)[:, :nstep]
    state = np.empty((batch, nstep, initial.shape[1]))
    rollout.rollout(model, data, initial, control, state=state)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        rollout.rollout(model, data, initial, control, state=state)
        times.append(time.perf_counter() - start)
    if not np.all(np.isfinite(state)):
        raise RuntimeError("MuJoCo rollout produced non-finite states")
    return batch * nstep / np.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", default="1,16,256,1024,4096,16384")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps-per-call", type=float, default=2e6, help="physics steps per timed call")
    parser.add_argument("--threads", type=int, default=2, help="MuJoCo rollout threads")
    args = parser.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    try:
        import mujoco
    except ImportError:
        mujoco = None
        print("mujoco is not importable (pip install mujoco): printing the jaxarm columns only")
    print(f"jax {jax.__version__}, {os.cpu_count()} CPUs visible, devices {jax.devices()}"
          + (f", mujoco {mujoco.__version__} with {args.threads} threads" if mujoco else ""))
    print(f"load average before: {os.getloadavg()[0]:.2f} (1 min)")
    header = f"{'batch':>7} | {'jaxarm f32':>12} | {'jaxarm f64':>12}"
    if mujoco:
        header += f" | {'MuJoCo f64':>12} | {'f32/MuJoCo':>10} | {'f64/MuJoCo':>10}"
    print("physics steps per second (median of", args.repeats, "calls)")
    print(header)
    print("-" * len(header))
    for batch in batches:
        f32 = jaxarm_steps_per_second(jnp.float32, batch, args.repeats, args.steps_per_call)
        with jax.enable_x64(True):
            f64 = jaxarm_steps_per_second(jnp.float64, batch, args.repeats, args.steps_per_call)
        row = f"{batch:>7} | {f32:>12,.0f} | {f64:>12,.0f}"
        if mujoco:
            reference = mujoco_steps_per_second(mujoco, batch, args.repeats, args.steps_per_call, args.threads)
            row += f" | {reference:>12,.0f} | {f32 / reference:>10.2f} | {f64 / reference:>10.2f}"
        print(row, flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
