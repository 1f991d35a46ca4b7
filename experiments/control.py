"""The paper's control model, Algorithm 1 (MSAP, "Musculor-Skeletal Arm Position"), as a vectorised closed loop.

Each control step (50 ms of physics with the excitation held, `jaxarm.control_step`):

1. observe the arm: joint angles and velocities, activations, normalised fibre lengths and velocities, the
   hand and the target (`Observation`);
2. if the hand-target distance is below epsilon the joint rotation is zero, otherwise the Position-Angle
   policy gives it: `dtheta = position_angle(obs)` (rad, (3,));
3. the Angle-Activation policy gives the excitations: `excitation = angle_activation(obs, dtheta)` ((9,),
   clipped to [0, 1] by the arm);
4. the arm advances one control step.

A policy is a `Policy`: a pure function `apply(config, params, obs, *args)` plus its static `config`
(hashable, part of the compiled code's identity) and its `params` (a pytree of arrays: network weights,
gains). Any of these plug in: the damped least-squares map and the classical PD + static-optimisation stage
(`experiments.reference`), NEAT networks (`network_policy` below, through `jaxneat.network.forward` and the
scaling of `experiments.features`), or any user function (an optax-trained MLP: `Policy(apply, None, weights)`).
A stateful policy (`Policy.memory` set, e.g. a recurrent NEAT network through `jaxneat.recurrent`) also
carries a memory through the control steps of a reach, in the loop's `lax.scan`: zero at the start of every
reach, one update per control step; a stateless one carries an empty memory (None), so its loop is the same
program as without memories.

`run_reaches` runs n targets at once (vmap over targets, one `lax.scan` over steps, one compilation per
shape and policy structure); `run_reaches_population` also maps over a population of policy parameters
(e.g. every genome of a NEAT generation), so a closed-loop fitness of a whole population is one call, which
may split the population over several devices. `as_one_program` lets several controller pairs share one
compiled loop (the evaluation of many combinations).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

import jaxarm
from experiments.features import AngleActivationFeatures, PositionAngleFeatures
from jaxneat.network import forward
from jaxneat.recurrent import RecurrentNetworks, recurrent_step_one

DEFAULT_EPSILON_M = 0.002  # MSAP stop radius (docs/reach_design.md): no rotation is commanded inside it
DEFAULT_STEPS = 60  # control steps of a reach (3 s at 50 ms)
POPULATION_AXIS = "population"  # the mesh axis of a population split over devices


class Observation(NamedTuple):
    """What the controllers may see at the start of a control step (one arm; SI units).

    theta (3,) rad, omega (3,) rad/s, activation (9,) in [0, 1], fiber_length (9,) l_M / l_opt,
    fiber_velocity (9,) v_M / v_max (negative = shortening), hand (2,) m, target (2,) m,
    target_rel (2,) = target - hand in m (the paper's range sensor), previous_excitation (9,) (zeros at the
    first step).
    """

    theta: jax.Array
    omega: jax.Array
    activation: jax.Array
    fiber_length: jax.Array
    fiber_velocity: jax.Array
    hand: jax.Array
    target: jax.Array
    target_rel: jax.Array
    previous_excitation: jax.Array


def observe(p, state: jaxarm.ArmState, target, previous_excitation=None) -> Observation:
    """The `Observation` of one arm in `state` reaching for `target` (2,) m."""
    l_norm, v_norm = jaxarm.fiber_state(p, state.theta, state.omega)
    hand = jaxarm.endpoint(p, state.theta)
    target = jnp.asarray(target, p.dtype)
    previous = jnp.zeros(9, p.dtype) if previous_excitation is None else previous_excitation
    return Observation(state.theta, state.omega, state.activation, l_norm, v_norm, hand, target,
                       target - hand, previous)


@functools.partial(jax.tree_util.register_dataclass, data_fields=["params"],
                   meta_fields=["apply", "config", "population_axes", "memory"])
@dataclasses.dataclass(frozen=True)
class Policy:
    """A controller stage: `apply(config, params, obs, *args)`.

    Position-Angle stage: `apply(config, params, obs) -> dtheta (3,)` in rad.
    Angle-Activation stage: `apply(config, params, obs, dtheta) -> excitation (9,)` in [0, 1].

    `apply` should be a module-level function and `config` a hashable value (a frozen dataclass, a tuple,
    None): both are static, so equal ones reuse the compiled loop. `params` is a pytree of arrays; in
    `run_reaches_population` the leaves selected by `population_axes` (a `jax.vmap` in_axes prefix of
    `params`: 0 = all leaves, (0, None) = the first element only, e.g. network weights but not the arm)
    carry a leading population axis.

    `memory`: None for a stateless stage. For a stateful one, a module-level function
    `memory(config, params) -> initial memory` (a pytree of arrays, for one member of a population), and then
    `apply(config, params, memory, obs, *args) -> (memory, output)`.
    """

    apply: Callable
    config: Any
    params: Any
    population_axes: Any = 0
    memory: Callable | None = None

    def __call__(self, obs: Observation, *args):
        if self.memory is not None:
            raise TypeError("a stateful policy (memory set) is stepped with step(memory, obs, ...), not called")
        return self.apply(self.config, self.params, obs, *args)

    def initial_memory(self):
        """The memory at the start of a reach: None (empty) for a stateless policy."""
        return None if self.memory is None else self.memory(self.config, self.params)

    def step(self, memory, obs: Observation, *args):
        """(memory, output) of one control step; a stateless policy passes its memory (None) through."""
        if self.memory is None:
            return memory, self.apply(self.config, self.params, obs, *args)
        return self.apply(self.config, self.params, memory, obs, *args)


class Trajectory(NamedTuple):
    """A batch of reaches, every field with a leading time axis T (one entry per control step, the state
    *after* the step), then the batch axes (targets n; population P before n in population runs).

    theta (T, ..., 3) rad, omega (T, ..., 3) rad/s, activation (T, ..., 9), hand (T, ..., 2) m,
    error_m (T, ...) hand-target distance, speed_mps (T, ...) hand speed |J omega|,
    dtheta (T, ..., 3) rad and excitation (T, ..., 9): the commands applied during the step (computed from
    the state before it); commanded (T, ...) bool: the distance was >= epsilon, so the Position-Angle policy
    was used. The start state is not included (it is the caller's `start_state`).
    """

    theta: jax.Array
    omega: jax.Array
    activation: jax.Array
    hand: jax.Array
    error_m: jax.Array
    speed_mps: jax.Array
    dtheta: jax.Array
    excitation: jax.Array
    commanded: jax.Array


def _reach(p, position_angle, angle_activation, start, target, steps, epsilon_m):
    """One reach; fields (steps, ...)."""

    def control(carry, _):
        state, previous, pa_memory, aa_memory = carry
        obs = observe(p, state, target, previous)
        distance = jnp.linalg.norm(obs.target_rel)
        commanded = distance >= epsilon_m
        pa_memory, rotation = position_angle.step(pa_memory, obs)
        dtheta = jnp.where(commanded, rotation, 0.0)
        aa_memory, excitation = angle_activation.step(aa_memory, obs, dtheta)
        excitation = jnp.clip(excitation, 0.0, 1.0)
        new = jaxarm.control_step(p, state, excitation)
        hand = jaxarm.endpoint(p, new.theta)
        speed = jnp.linalg.norm(jaxarm.endpoint_jacobian(p, new.theta) @ new.omega)
        record = Trajectory(new.theta, new.omega, new.activation, hand, jnp.linalg.norm(target - hand), speed,
                            dtheta, excitation, commanded)
        return (new, excitation, pa_memory, aa_memory), record

    initial = (start, jnp.zeros(9, p.dtype), position_angle.initial_memory(), angle_activation.initial_memory())
    return jax.lax.scan(control, initial, None, length=steps)[1]


def _check(p, start_state, targets, steps, epsilon_m):
    targets = jnp.asarray(targets, p.dtype)
    if targets.ndim != 2 or targets.shape[1] != 2 or targets.shape[0] < 1:
        raise ValueError(f"targets must have shape (n, 2) with n >= 1, got {targets.shape}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    if not (isinstance(epsilon_m, (int, float)) and math.isfinite(epsilon_m) and epsilon_m >= 0):
        raise ValueError(f"epsilon_m must be a finite number >= 0, got {epsilon_m!r}")
    n = targets.shape[0]
    start = jaxarm.ArmState(*(jnp.asarray(x, p.dtype) for x in start_state))
    sizes = (3, 3, 9)
    if all(x.shape == (k,) for x, k in zip(start, sizes)):
        # one start for every target: broadcast, so both forms share one compiled loop
        start = jaxarm.ArmState(*(jnp.broadcast_to(x, (n, k)) for x, k in zip(start, sizes)))
    elif not all(x.shape == (n, k) for x, k in zip(start, sizes)):
        raise ValueError(f"start_state fields must have shapes (3,), (3,), (9,) (one start for every target) or "
                         f"({n}, 3), ({n}, 3), ({n}, 9) (one per target), got "
                         f"{tuple(x.shape for x in start)}")
    return start, targets


@functools.partial(jax.jit, static_argnames=("steps",))
def _run(p, position_angle, angle_activation, start, targets, steps, epsilon_m):
    reach = functools.partial(_reach, p, position_angle, angle_activation, steps=steps, epsilon_m=epsilon_m)
    return jax.vmap(reach, out_axes=1)(start, targets)


def run_reaches(p, position_angle: Policy, angle_activation: Policy, start_state, targets,
                steps: int = DEFAULT_STEPS, epsilon_m: float = DEFAULT_EPSILON_M) -> Trajectory:
    """Algorithm 1 (MSAP) for every target at once: a `Trajectory` with fields (steps, n, ...).

    p: `jaxarm.ArmParams`. position_angle, angle_activation: `Policy` stages (module docstring).
    start_state: a `jaxarm.ArmState`, one for all targets (fields (3,), (3,), (9,)) or one per target
    (fields (n, 3), (n, 3), (n, 9)). targets (n, 2) in m, in the frame of `jaxarm.endpoint`.
    steps: control steps of `p.control_interval_s` each. epsilon_m: MSAP stop radius in m.
    Compiled once per (shapes, steps, policy structure); epsilon_m and all parameters are traced.
    """
    start, targets = _check(p, start_state, targets, steps, epsilon_m)
    return _run(p, position_angle, angle_activation, start, targets, steps, jnp.asarray(epsilon_m, p.dtype))


def _switch_memory(branches, params):
    _, members = params
    return tuple(None if memory is None else memory(config, member)
                 for (_, config, memory), member in zip(branches, members))


def _switch_apply(branches, params, memory, obs, *args):
    """Branch `index` of the stages `branches` ((apply, config, memory) each): its output, and the memories
    with its own stepped (a stateless policy's memory is None)."""
    index, members = params
    dtype = obs.theta.dtype

    def branch(k):
        apply, config, stateful = branches[k]

        def run(memories):
            if stateful is None:
                return memories, jnp.asarray(apply(config, members[k], obs, *args), dtype)
            own, out = apply(config, members[k], memories[k], obs, *args)
            return memories[:k] + (own,) + memories[k + 1:], jnp.asarray(out, dtype)

        return run

    return jax.lax.switch(index, [branch(k) for k in range(len(branches))], memory)


def _switch(policies: list[Policy], index: int) -> Policy:
    """One stage that runs `policies[index]`, with `index` a traced parameter: every index is the same
    program. Stateful if one of `policies` is."""
    branches = tuple((policy.apply, policy.config, policy.memory) for policy in policies)
    stateful = any(memory is not None for _, _, memory in branches)
    params = (jnp.asarray(index, jnp.int32), tuple(policy.params for policy in policies))
    if stateful:
        return Policy(_switch_apply, branches, params, memory=_switch_memory)
    return Policy(_stateless_switch, branches, params)


def _stateless_switch(branches, params, obs, *args):
    return _switch_apply(branches, params, (None,) * len(branches), obs, *args)[1]


def as_one_program(pairs: list[tuple[Policy, Policy]]) -> list[tuple[Policy, Policy]]:
    """The (position_angle, angle_activation) `pairs` as pairs that `run_reaches` compiles once for all: the
    distinct stages (by identity) become the branches of one stage each (`jax.lax.switch` on a traced index),
    so the new pairs differ only in parameters. A pair runs only its own branches; outputs agree with the
    original pair's to float rounding (another program)."""
    def shared(stages):
        distinct = list({id(stage): stage for stage in stages}.values())
        return [_switch(distinct, next(k for k, d in enumerate(distinct) if d is stage)) for stage in stages]

    return list(zip(shared([pa for pa, _ in pairs]), shared([aa for _, aa in pairs])))


@functools.partial(jax.jit, static_argnames=("steps", "axes"))
def _run_population(p, position_angle, angle_activation, start, targets, steps, epsilon_m, axes):
    def one(pa_params, aa_params):
        pa = dataclasses.replace(position_angle, params=pa_params)
        aa = dataclasses.replace(angle_activation, params=aa_params)
        reach = functools.partial(_reach, p, pa, aa, steps=steps, epsilon_m=epsilon_m)
        return jax.vmap(reach, out_axes=1)(start, targets)

    return jax.vmap(one, in_axes=axes, out_axes=1)(position_angle.params, angle_activation.params)


def _prefix_map(fn, axes, params):
    """fn(axis, subtree) over the subtrees of `params` that the vmap in_axes prefix `axes` selects."""
    return jax.tree.map(fn, axes, params, is_leaf=lambda node: node is None)


@functools.partial(jax.jit, static_argnames=("steps", "axes", "mesh"))
def _run_population_sharded(p, position_angle, angle_activation, start, targets, steps, epsilon_m, axes, mesh):
    """`_run_population` with the population axis split over `mesh`'s devices: every device runs its own
    members (`jax.shard_map`); the members are independent, so nothing is exchanged."""
    split, whole = PartitionSpec(POPULATION_AXIS), PartitionSpec()
    spec = lambda axis, subtree: jax.tree.map(lambda _: split if axis == 0 else whole, subtree)

    def shard(pa_params, aa_params, p, start, targets, epsilon_m):
        pa = dataclasses.replace(position_angle, params=pa_params)
        aa = dataclasses.replace(angle_activation, params=aa_params)
        return _run_population(p, pa, aa, start, targets, steps, epsilon_m, axes)

    params = (position_angle.params, angle_activation.params)
    in_specs = (*(_prefix_map(spec, axis, tree) for axis, tree in zip(axes, params)), whole, whole, whole, whole)
    mapped = jax.shard_map(shard, mesh=mesh, in_specs=in_specs, out_specs=PartitionSpec(None, POPULATION_AXIS),
                           check_vma=False)
    return mapped(*params, p, start, targets, epsilon_m)


def _population_size(axes, params) -> int:
    """The leading size P of every population leaf of the stages' `params` (a ValueError unless one)."""
    sizes = set(jax.tree.leaves([_prefix_map(lambda a, sub: [jnp.shape(x)[0] for x in jax.tree.leaves(sub)]
                                             if a == 0 else [], axis, tree)
                                 for axis, tree in zip(axes, params)]))
    if len(sizes) != 1:
        raise ValueError(f"the population's parameters must share one leading size, got {sorted(sizes)}")
    return sizes.pop()


def _padded(axes, params, size: int):
    """The stages' `params` with every population leaf extended to `size` members by copies of member 0."""
    def pad(leaf):
        xp = np if isinstance(leaf, np.ndarray) else jnp
        return xp.concatenate([leaf, xp.repeat(leaf[:1], size - leaf.shape[0], axis=0)])

    return tuple(_prefix_map(lambda a, sub: jax.tree.map(pad, sub) if a == 0 else sub, axis, tree)
                 for axis, tree in zip(axes, params))


def run_reaches_population(p, position_angle: Policy, angle_activation: Policy, start_state, targets,
                           steps: int = DEFAULT_STEPS, epsilon_m: float = DEFAULT_EPSILON_M,
                           population: str = "angle_activation", devices=None) -> Trajectory:
    """`run_reaches` for every member of a population of policies: fields (steps, P, n, ...).

    population: which stage's `params` carry the leading population axis P: "position_angle",
    "angle_activation" or "both" (then both have the same P). Every member runs all n targets.
    devices: None or a single device (one program, where JAX puts the computation, as without the argument)
    or a sequence of devices to split the population over (padded with copies of its first member to a
    multiple of their number; one program per device, run side by side). The members are independent, so the
    split changes no member's result beyond float rounding (another program). On a CPU, `jax_num_cpu_devices`
    makes one device per core.
    """
    choices = {"position_angle": (True, False), "angle_activation": (False, True), "both": (True, True)}
    if population not in choices:
        raise ValueError(f"population must be one of {', '.join(choices)}, got {population!r}")
    start, targets = _check(p, start_state, targets, steps, epsilon_m)
    axes = tuple(policy.population_axes if batched else None
                 for policy, batched in zip((position_angle, angle_activation), choices[population]))
    epsilon_m = jnp.asarray(epsilon_m, p.dtype)
    if devices is None or len(devices) == 1:
        return _run_population(p, position_angle, angle_activation, start, targets, steps, epsilon_m, axes)
    params = (position_angle.params, angle_activation.params)
    size = _population_size(axes, params)
    padded = _padded(axes, params, -(-size // len(devices)) * len(devices))
    traj = _run_population_sharded(p, dataclasses.replace(position_angle, params=padded[0]),
                                   dataclasses.replace(angle_activation, params=padded[1]), start, targets, steps,
                                   epsilon_m, axes, Mesh(np.array(devices), (POPULATION_AXIS,)))
    return jax.tree.map(lambda field: field[:, :size], traj)


# ---------------------------------------------------------------------------------------------------------
# NEAT networks as policies
# ---------------------------------------------------------------------------------------------------------


def _network_position_angle(features, params, obs):
    net, p = params
    return features.decode(forward(net, features.encode(obs, p)))


def _network_angle_activation(features, params, obs, dtheta):
    net, p = params
    return features.decode(forward(net, features.encode(obs, dtheta, p)))


def _recurrent_network(features, params, memory, obs, *args):
    net, p = params
    memory, y = recurrent_step_one(net, memory, features.encode(obs, *args, p))
    return memory, features.decode(y)


def _zero_node_values(features, params):
    net, _ = params
    return jnp.zeros(net.node_bias.shape, jnp.float32)


def network_policy(net, features, p) -> Policy:
    """A NEAT network (`jaxneat.network.Networks` of one genome, or of P genomes for
    `run_reaches_population`) as a policy stage, with the input/output scaling `features`
    (`experiments.features.PositionAngleFeatures` or `AngleActivationFeatures`) for the arm `p`.

    A `jaxneat.recurrent.RecurrentNetworks` gives a stateful stage: one `recurrent_step_one` per control
    step, its node values the memory (zero at the start of every reach)."""
    if isinstance(features, PositionAngleFeatures):
        apply = _network_position_angle
    elif isinstance(features, AngleActivationFeatures):
        apply = _network_angle_activation
    else:
        raise TypeError(f"features must be PositionAngleFeatures or AngleActivationFeatures, "
                        f"got {type(features).__name__}")
    if net.num_inputs != features.num_inputs or net.num_outputs != features.num_outputs:
        raise ValueError(f"network has {net.num_inputs} inputs and {net.num_outputs} outputs; the features "
                         f"need {features.num_inputs} and {features.num_outputs}")
    if isinstance(net, RecurrentNetworks):
        return Policy(_recurrent_network, features, (net, p), population_axes=(0, None), memory=_zero_node_values)
    return Policy(apply, features, (net, p), population_axes=(0, None))
