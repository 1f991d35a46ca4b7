"""Static model of the planar 3-link, 9-muscle arm: `ArmParams` and `default_params`.

Geometry and inertia: Tahara, Luo & Arimoto, "On control mechanism of human-like reaching movements with
musculo-skeletal redundancy", IROS 2006, through the numbers of D. Stanev's public re-implementation
(`arm_model/model.py`). Muscle model: De Groote et al., J. Biomech. Eng. 2016 (curves, activation law);
Thelen, J. Biomech. Eng. 2003 (passive curve). Everything is in SI units; the derivation of each number is
in docs/arm_model.md §4 and in the comments below.

Muscle paths are straight lines between an origin point and an insertion point, each fixed in the frame of
one body: body 0 is the trunk (the base frame, at the shoulder, x lateral, y forward), bodies 1, 2, 3 are the
upper arm, forearm and hand, each with its x axis along the link from its proximal joint. Muscles, in the
order used everywhere: 1 shoulder flexor, 2 shoulder extensor, 3 elbow flexor, 4 elbow extensor,
5 shoulder-elbow flexor, 6 shoulder-elbow extensor, 7 wrist flexor, 8 wrist extensor, 9 elbow-wrist flexor.

Operating point (why the tendon offsets are what they are): with a rigid tendon the fibre length is
l_M = l_MT(theta) - l_TS. At l_M = l_opt at the reference posture (the specification's first choice) the
moment arms that grow as a muscle shortens make co-contraction statically unstable (positive eigenvalues of
the linearised dynamics) and uniformly co-contracted muscles drive the arm onto its joint stops.
`default_params` instead puts every fibre at `reference_fiber_length` = 0.9 l_opt at the reference posture,
on the ascending limb of the force-length curve, where a shortening fibre weakens; then uniform
co-contraction (a = 0.1-0.3) brings the arm from anywhere in the workspace to one interior rest posture
whose linearised dynamics are stable. F_max is divided by f_L(0.9) so that the isometric strength at the
reference posture keeps its targets. Measured eigenvalues and limits of this choice: README (jaxarm
section); tests/test_arm_dynamics.py checks it.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxarm.muscles import force_length, with_operating_point

MUSCLE_NAMES = (
    "shoulder flexor",
    "shoulder extensor",
    "elbow flexor",
    "elbow extensor",
    "shoulder-elbow flexor",
    "shoulder-elbow extensor",
    "wrist flexor",
    "wrist extensor",
    "elbow-wrist flexor",
)
INTEGRATORS = ("semi_implicit_euler", "rk4")
# F_max (N) that give the target isometric torques at theta_ref with every fibre at l_opt (docs/arm_model.md §4).
FORCES_AT_OPTIMAL_LENGTH_N = (1061.0, 611.0, 1265.0, 1038.0, 407.0, 334.0, 377.0, 158.0, 171.0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ArmParams:
    """The arm's constants. Array fields are pytree leaves; `static` fields are part of the tree structure
    (changing them recompiles), because they fix array shapes, loop lengths or code paths.

    Shapes: (3,) per joint or link, (9,) per muscle, (9, 2) per muscle attachment point (x, y in the frame of
    its body, m). All angles are in rad.
    """

    link_lengths_m: jax.Array  # (3,) upper arm, forearm, hand
    com_distances_m: jax.Array  # (3,) centre of mass from the link's proximal joint
    link_masses_kg: jax.Array  # (3,)
    link_inertias_kgm2: jax.Array  # (3,) about the link's centre of mass, axis normal to the plane
    origin_points_m: jax.Array  # (9, 2) in the frame of body origin_bodies[i]
    insertion_points_m: jax.Array  # (9, 2) in the frame of body insertion_bodies[i]
    max_isometric_force_n: jax.Array  # (9,) F_max
    optimal_fiber_length_m: jax.Array  # (9,) l_opt
    tendon_slack_length_m: jax.Array  # (9,) rigid-tendon offset: fibre length = l_MT - this (may be < 0)
    max_contraction_velocity_lopt_per_s: jax.Array  # () v_max in optimal fibre lengths per second
    activation_time_constant_s: jax.Array  # () tau_act
    deactivation_time_constant_s: jax.Array  # () tau_deact
    activation_smoothness: jax.Array  # () b of the smooth activation law (dimensionless)
    joint_damping_nms_per_rad: jax.Array  # (3,) viscous joint damping B
    joint_lower_rad: jax.Array  # (3,) range of motion, lower end
    joint_upper_rad: jax.Array  # (3,) range of motion, upper end
    stop_stiffness_nm_per_rad: jax.Array  # (3,) K of the soft joint stops (N m/rad), full past the transition
    stop_damping_nms_per_rad: jax.Array  # (3,) C of the soft joint stops (N m s/rad), acting only past a limit
    stop_transition_rad: jax.Array  # () w: depth over which the stops' stiffness and damping ramp in
    reference_posture_rad: jax.Array  # (3,) theta_ref: where the operating point is set, `rest_state` default
    physics_dt_s: jax.Array  # () default physics step
    origin_bodies: tuple = dataclasses.field(metadata=dict(static=True))  # 9 body indices 0..3
    insertion_bodies: tuple = dataclasses.field(metadata=dict(static=True))  # 9 body indices 0..3
    substeps: int = dataclasses.field(metadata=dict(static=True))  # physics steps per control step
    integrator: str = dataclasses.field(metadata=dict(static=True))  # one of INTEGRATORS

    @property
    def dtype(self):
        """The floating dtype every computation with these parameters runs in."""
        return self.link_lengths_m.dtype

    @property
    def control_interval_s(self):
        """Duration of one `control_step`: substeps x physics_dt_s (s)."""
        return self.substeps * self.physics_dt_s


def _degrees(*values):
    return [math.radians(v) for v in values]


def default_params(dtype=jnp.float32, integrator="semi_implicit_euler", reference_fiber_length=0.9):
    """The default arm in `dtype` (float32 or float64; float64 needs `jax_enable_x64`).

    integrator: "semi_implicit_euler" (physics step 1 ms, 50 substeps) or "rk4" (2 ms, 25 substeps); both give
        a 50 ms control step. Every scheme goes unstable at 5-10 ms (docs/arm_model.md §5.3).
    reference_fiber_length: normalised fibre length l_M / l_opt of every muscle at the reference posture;
        0.9 puts the muscles on the ascending limb, which makes co-contraction stable (module docstring).
    """
    dtype = jnp.dtype(dtype)
    if dtype not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}")
    if dtype == jnp.float64 and not jax.config.jax_enable_x64:
        raise ValueError(
            "dtype float64 needs 64-bit JAX: jax.config.update('jax_enable_x64', True) "
            "or run inside `with jax.enable_x64(True):`"
        )
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    if not 0.3 <= reference_fiber_length <= 1.6:
        raise ValueError(
            f"reference_fiber_length must be in [0.3, 1.6] (l_opt units), got {reference_fiber_length}")

    L1, L2, L3 = 0.31, 0.27, 0.15  # m, Tahara via Stanev
    # Attachment distances of docs/arm_model.md §2/§4 (gamma_i proximal, s_i distal, omega_i1/i2 bi-articular), m.
    g1, s1 = 0.055, 0.080
    g2, s2 = 0.055, 0.110
    g3, s3 = 0.090, 0.030
    g4, s4 = 0.070, 0.030
    w51, w52 = 0.040, 0.045
    w61, w62 = 0.040, 0.045
    g7, s7 = 0.050, 0.048
    g8, s8 = 0.210, 0.050
    w91, w92 = 0.050, 0.030
    # (body, x, y) of each origin and insertion; a proximal attachment at distance g before joint k sits on the
    # proximal link at x = L - g, a distal one at +s along the distal link, or -s behind the joint (extensors).
    origins = [(0, -g1, 0.0), (0, g2, 0.0), (1, L1 - g3, 0.0), (1, L1 - g4, 0.0), (0, -w51, 0.0),
               (0, w61, 0.0), (2, L2 - g7, 0.0), (2, L2 - g8, 0.0), (1, L1 - w91, 0.0)]
    insertions = [(1, s1, 0.0), (1, s2, 0.0), (2, s3, 0.0), (2, -s4, 0.0), (2, w52, 0.0),
                  (2, -w62, 0.0), (3, s7, 0.0), (3, -s8, 0.0), (3, w92, 0.0)]

    def array(values):
        return jnp.asarray(np.asarray(values, dtype=np.float64), dtype=dtype)

    operating_force_fraction = float(force_length(reference_fiber_length))
    steps = {"semi_implicit_euler": (1e-3, 50), "rk4": (2e-3, 25)}
    dt_s, substeps = steps[integrator]
    params = ArmParams(
        link_lengths_m=array([L1, L2, L3]),
        com_distances_m=array([0.165, 0.135, 0.075]),  # Tahara via Stanev (L_g)
        link_masses_kg=array([1.93, 1.32, 0.35]),  # Tahara via Stanev
        link_inertias_kgm2=array([0.0141, 0.0120, 0.0010]),  # Tahara via Stanev
        origin_points_m=array([o[1:] for o in origins]),
        insertion_points_m=array([i[1:] for i in insertions]),
        # docs/arm_model.md §4 calibrated F_max so that the peak isometric torques at theta_ref, with every fibre at
        # l_opt, are shoulder 60/45, elbow 60/45, wrist 12/7 N m (flexion/extension), with bi-articular shares
        # of 30 % (5, elbow flexion), 33 % (6, elbow extension) and 35 % (9, wrist flexion). The same torques
        # hold at the operating point: divide by f_L(reference_fiber_length) (1.067 at 0.9).
        max_isometric_force_n=array(np.asarray(FORCES_AT_OPTIMAL_LENGTH_N) / operating_force_fraction),
        # Rule of docs/arm_model.md §4: l_opt = (largest excursion of l_MT from its reference value over the range
        # of motion) / 0.35, so fibres stay within +-0.35 l_opt of their reference length.
        optimal_fiber_length_m=array([0.178, 0.164, 0.097, 0.089, 0.253, 0.252, 0.074, 0.121, 0.222]),
        tendon_slack_length_m=array(np.zeros(9)),  # set by with_operating_point below
        max_contraction_velocity_lopt_per_s=array(10.0),  # Zajac 1989; OpenSim arm26
        activation_time_constant_s=array(0.010),  # arm26, MuJoCo and Millard defaults
        deactivation_time_constant_s=array(0.040),
        activation_smoothness=array(10.0),  # De Groote 2016 law; b = 10 as OpenSim recommends
        joint_damping_nms_per_rad=array([0.05, 0.05, 0.05]),  # Stanev model.py
        joint_lower_rad=array(_degrees(10.0, 5.0, 5.0)),  # docs/arm_model.md §4: keeps moment arms away from 0, pi
        joint_upper_rad=array(_degrees(150.0, 150.0, 100.0)),
        # Soft joint stops (jaxarm.dynamics.joint_damping_and_limit_torques), sized per joint to arrest the
        # fastest joint speeds measured at a stop under constant excitations in [0, 1]^9 (about 27, 50 and
        # 107 rad/s: the light hand whips when the elbow stops) within 5 deg. The 1 ms step takes them
        # implicitly (stable for any K, C); each also stays, on the smallest effective inertia of its joint
        # I = 1 / (M^-1)_jj = (0.110, 0.0130, 0.00157) kg m^2, inside the stability bound of an explicit
        # semi-implicit Euler step of `state_derivative` at 1 ms for a damped oscillator,
        # (omega_n dt)^2 + 2 (C / I) dt < 4: omega_n dt = sqrt(K / I) dt = (0.30, 0.55, 0.70),
        # (C / I) dt = (0.64, 1.38, 1.15).
        stop_stiffness_nm_per_rad=array([10000.0, 4000.0, 770.0]),
        stop_damping_nms_per_rad=array([70.0, 18.0, 1.8]),
        # Wide enough that the quadratic onset spreads a stop's first contact over a few 1 ms steps, narrow
        # enough that the full stiffness and damping act well before the 5 deg the stops may be passed by.
        stop_transition_rad=array(math.radians(1.5)),
        reference_posture_rad=array(_degrees(80.0, 80.0, 50.0)),  # mid posture of docs/arm_model.md §4
        physics_dt_s=array(dt_s),
        origin_bodies=tuple(o[0] for o in origins),
        insertion_bodies=tuple(i[0] for i in insertions),
        substeps=substeps,
        integrator=integrator,
    )
    return with_operating_point(params, reference_fiber_length)
