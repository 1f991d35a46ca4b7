"""NEAT hyperparameters: a frozen, validated dataclass with presets and TOML loading.

Option names follow neat-python where the meaning is the same (``pop_size``, ``conn_add_prob``,
``weight_mutate_rate``, ``compatibility_threshold``, ...). Per-gene rates mean what they mean in neat-python:
for every gene, with probability ``*_mutate_rate`` the value is perturbed by ``*_mutate_power`` times a
standard Gaussian (``*_mutate_type = "gaussian"``, neat-python) or by a uniform draw from
[-power, power] (``"uniform"``, the paper's "uniformly perturbed"), otherwise with probability
``*_replace_rate`` it is replaced by a fresh initial value.
The NEAT paper's per-genome weight-mutation probability (80 %) is ``weight_mutate_genome_prob``.

The ``paper`` preset holds the settings of Stanley & Miikkulainen (2002), "Evolving Neural Networks through
Augmenting Topologies", Evolutionary Computation 10(2), section 4 / appendix; ``PAPER_OPEN_CHOICES`` documents
the values the paper leaves open. The ``neat-python`` preset mirrors neat-python's stock XOR example config.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from typing import Any

from jaxneat.activations import ACTIVATION_NAMES
from jaxneat.genome import next_pow2

HIDDEN_NODE_ROOM = 24  # hidden nodes the automatic node capacity holds (XOR: 32 slots; 21 -> 9 nets: 64)
CONNS_PER_HIDDEN_NODE = 4  # connections the automatic connection capacity adds per hidden node of room


class ConfigError(ValueError):
    """A config key is unknown, has the wrong type or lies outside its allowed range."""


@dataclasses.dataclass(frozen=True)
class NEATConfig:
    # Problem. ``num_inputs`` counts the problem's inputs only; the bias is the engine's own.
    num_inputs: int
    num_outputs: int
    pop_size: int = 150
    bias_node: bool = True  # a bias input node of value 1 (NEAT paper); False: per-node biases only
    initial_connection: str = "full"  # every input (and the bias node) connected to every output
    feed_forward: bool = True  # False: recurrent connections (cycles, self-loops) allowed; see jaxneat.recurrent

    # Node activations (names from jaxneat.activations).
    activation_default: str = "steep_sigmoid"
    activation_options: tuple[str, ...] = ("steep_sigmoid",)
    activation_mutate_rate: float = 0.0  # per hidden node (and output node unless output_activation is set)
    output_activation: str | None = None  # fixed activation of every output node; None: like hidden nodes

    # Node bias, per gene (neat-python semantics); inputs and the bias node have none.
    bias_init_mean: float = 0.0
    bias_init_stdev: float = 0.0
    bias_init_type: str = "gaussian"
    bias_min_value: float = -30.0
    bias_max_value: float = 30.0
    bias_mutate_power: float = 0.0
    bias_mutate_type: str = "gaussian"
    bias_mutate_rate: float = 0.0
    bias_replace_rate: float = 0.0

    # Node response (multiplies the weighted input sum), per gene.
    response_init_mean: float = 1.0
    response_init_stdev: float = 0.0
    response_init_type: str = "gaussian"
    response_min_value: float = -30.0
    response_max_value: float = 30.0
    response_mutate_power: float = 0.0
    response_mutate_type: str = "gaussian"
    response_mutate_rate: float = 0.0
    response_replace_rate: float = 0.0

    # Connection weights. "gaussian": N(mean, stdev); "uniform": U(mean - 2 stdev, mean + 2 stdev), both
    # clipped to [min, max] (neat-python's definitions).
    weight_init_mean: float = 0.0
    weight_init_stdev: float = 1.0
    weight_init_type: str = "gaussian"
    weight_min_value: float = -30.0
    weight_max_value: float = 30.0
    weight_mutate_power: float = 0.5
    weight_mutate_type: str = "gaussian"  # perturbation: "gaussian" N(0, power) or "uniform" U(-power, power)
    weight_mutate_genome_prob: float = 1.0  # probability that an offspring's weights are mutated at all
    weight_mutate_rate: float = 0.8
    weight_replace_rate: float = 0.1

    # Structural mutations, per offspring.
    node_add_prob: float = 0.03
    node_add_split_bias: bool = True  # False: never split a connection from the bias node (unless it is the
    # genome's only enabled connection): a hidden node fed by the bias alone is a constant
    node_add_split_disabled: bool = False  # True: any connection gene may be split, disabled ones too
    # (neat-python); False: enabled ones only (the paper)
    node_add_zero_bias: bool = False  # True: a new node starts with bias 0 (neat-python 2.0), else a fresh
    # initial bias
    node_add_new_ids: bool = False  # True: every added node gets an id of its own (neat-python), so genomes that
    # split the same connection hold different nodes and genes; False: the same split gives the same node
    # for the whole run (historical markings, jaxneat.innovation)
    conn_add_prob: float = 0.05
    conn_add_pair: str = "admissible"  # the new connection: uniform among the pairs that can be added (it fails
    # only when there is none), or "random" (neat-python): a source drawn among the inputs, bias node and hidden
    # nodes and a target among the hidden and output nodes, added only if that pair is new and closes no cycle
    node_delete_prob: float = 0.0  # a random hidden node and every connection to or from it are removed
    conn_delete_prob: float = 0.0  # a random connection gene is removed (neat-python; the NEAT paper has neither)
    single_structural_mutation: bool = False  # True: at most one of add node / delete node / add connection /
    # delete connection per offspring, one draw (probabilities scaled down when they sum above 1; neat-python)
    mutate_attributes_with_structure: bool = True  # False: an offspring that got a structural mutation gets no
    # weight, bias, response, activation or enabled mutation in that generation (Stanley's reference code)
    mutation_order: str = "attributes_first"  # attribute mutations, then add node, add connection, delete node,
    # delete connection; or "neat-python": add node, delete node, add connection, delete connection, then the
    # attribute mutations of every gene, the new ones included
    enabled_mutate_rate: float = 0.0  # per connection gene: the enabled flag is redrawn (50/50)

    # Crossover.
    mutate_only_prob: float = 0.25  # offspring from mutation without crossover
    mate_only_prob: float = 0.0  # crossover offspring left unmutated (Stanley's reference code: 0.2), unless
    # both parents carry the same genes and weights (then the child would be a copy)
    interspecies_mating_rate: float = 0.001
    crossover_disable_prob: float = 0.75  # a gene disabled in either parent is disabled in the child
    crossover_enabled_rule: str = "paper"  # where that probability applies: "paper", to every gene disabled in
    # either parent (else it is enabled); "neat-python", to matching genes only, whose flag first comes from
    # either parent at random (disjoint and excess genes keep their flag)
    crossover_tie_genes: str = "union"  # parents of equal fitness: the child inherits the disjoint and excess
    # genes of both ("union"), of the parent with fewer genes only ("smaller", Stanley's reference code), or of
    # either parent, at random ("either", neat-python)
    innovation_scope: str = "run"  # one innovation number per (in, out) pair for the whole run ("run"), or the
    # paper's and neat-python's list of one generation ("generation"): a pair created again in a later
    # generation gets a new number, so crossover aligns it with no earlier copy (jaxneat.innovation)

    # Compatibility distance delta = c1 E / N + c2 D / N + c3 W.
    compatibility_threshold: float = 3.0
    compatibility_excess_coefficient: float = 1.0  # c1
    compatibility_disjoint_coefficient: float = 1.0  # c2
    compatibility_weight_coefficient: float = 0.4  # c3
    compatibility_normalize_min_genes: int = 20  # N = 1 while the larger genome has fewer genes than this
    species_representative: str = "random"  # who represents a species in the next speciation: a random member
    # (the paper) or its best member ("champion", Stanley's reference code)
    compatibility_distance: str = "paper"  # delta above, or "neat-python": genes matched by (in, out) pair,
    # (c2 (E + D) + c3 sum over the matching genes of (|weight difference| + [enabled differs])) / N plus the
    # same over the node genes (jaxneat.species.compatibility, jaxneat.node_distance); needs speciation =
    # "neat-python", compatibility_normalize_min_genes = 0 and c1 = c2
    speciation: str = "first_within"  # a genome joins the first species within the threshold (the paper), or
    # "neat-python": each species first takes the genome closest to its representative as the new one, then
    # every other genome joins the closest within the threshold (jaxneat.species.speciate)
    target_num_species: int = 0  # > 0: adjust the threshold each generation towards this many species
    compatibility_threshold_step: float = 0.3
    compatibility_threshold_min: float = 0.3

    # Stagnation.
    max_stagnation: int = 15
    species_elitism: int = 2  # the best species are never removed for stagnation
    species_fitness_func: str = "max"
    # > 0: when the population's best fitness has not beaten its record for this many generations, only the
    # two best species reproduce, from their champions alone, half the population each (Stanley's reference
    # code, "delta coding", there after 20 generations); 0: off
    population_stagnation: int = 0

    # Reproduction.
    elitism: int = 1  # best members of a species copied unchanged ...
    elitism_min_species_size: int = 6  # ... when the species has at least this many members
    survival_threshold: float = 0.2  # fraction of each species allowed to be a parent (at least 2)
    fitness_offset: str = "min"  # sharing uses fitness - offset: "zero" (fitness must be >= 0) or "min"
    offspring_allocation: str = "proportional"  # offspring per species: in proportion to its shared fitness
    # (the paper), or "neat-python": half the way from its size to its share, at least min_species_size (and
    # elitism) each (jaxneat.reproduction.neat_python_offspring)
    min_species_size: int = 1  # with offspring_allocation = "neat-python"
    reset_on_extinction: bool = False

    # Padded capacities, reserved at init so that the evaluation's shapes stay fixed for the run (0: automatic,
    # the next power of two holding the fixed nodes plus HIDDEN_NODE_ROOM hidden nodes, and the initial
    # connections plus CONNS_PER_HIDDEN_NODE per hidden node); a genome that needs more grows the capacity to
    # the next power of two, up to max_*_capacity (0: unlimited), beyond which the mutation is refused.
    initial_node_capacity: int = 0
    initial_conn_capacity: int = 0
    max_node_capacity: int = 0
    max_conn_capacity: int = 0
    depth_capacity: int = 0  # deepest network evaluated without new shapes (0: automatic, the node capacity's
    # bound, see jaxneat.network_build.default_depth_capacity; smaller makes jax.vmap(forward) faster)

    # Gradient refinement (jaxneat.refine; off while refine_every = 0): every refine_every generations the
    # refine_top best genomes of every species take refine_steps Adam steps on a differentiable loss.
    refine_every: int = 0
    refine_steps: int = 10
    refine_learning_rate: float = 0.01
    refine_mode: str = "lamarckian"  # refined weights written back (inherited), or "baldwinian": fitness only
    refine_top: int = 1
    refine_biases: bool = True  # refine the node biases too (else the connection weights only)
    refine_clip_norm: float = 0.0  # clip each step's gradient to this global norm before Adam (0: no clipping)

    def __post_init__(self):
        _validate(self)

    @property
    def num_fixed_nodes(self) -> int:
        return self.num_inputs + int(self.bias_node) + self.num_outputs

    @property
    def num_initial_conns(self) -> int:
        """Connections of the initial fully connected genome."""
        return (self.num_inputs + int(self.bias_node)) * self.num_outputs

    @property
    def node_capacity(self) -> int:
        """Node capacity reserved at init (``initial_node_capacity``, or automatic within the maximum)."""
        automatic = next_pow2(self.num_fixed_nodes + HIDDEN_NODE_ROOM)
        return self.initial_node_capacity or min(automatic, self.max_node_capacity or automatic)

    @property
    def conn_capacity(self) -> int:
        """Connection capacity reserved at init (``initial_conn_capacity``, or automatic within the maximum)."""
        automatic = next_pow2(self.num_initial_conns + CONNS_PER_HIDDEN_NODE * HIDDEN_NODE_ROOM)
        return self.initial_conn_capacity or min(automatic, self.max_conn_capacity or automatic)

    def refine_due(self, generation: int) -> bool:
        """Whether generation ``generation`` gets gradient refinement (refine_every > 0 and divides it)."""
        return self.refine_every > 0 and generation % self.refine_every == 0

    def replace(self, **changes) -> "NEATConfig":
        _check_keys(changes)
        return dataclasses.replace(self, **_coerce_all(changes))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["activation_options"] = list(self.activation_options)
        return d

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "NEATConfig":
        values = dict(values)
        preset = values.pop("preset", None)
        if preset is not None:
            return cls.preset(preset, **values)
        _check_keys(values)
        for key in ("num_inputs", "num_outputs"):
            if key not in values:
                raise ConfigError(f"{key}: required")
        return cls(**_coerce_all(values))

    @classmethod
    def from_toml(cls, path) -> "NEATConfig":
        """Load a flat TOML table of options; an optional ``preset = "paper"`` key starts from a preset."""
        with open(path, "rb") as f:
            return cls.from_dict(tomllib.load(f))

    @classmethod
    def preset(cls, name: str, *, num_inputs: int, num_outputs: int, **overrides) -> "NEATConfig":
        if name not in PRESETS:
            raise ConfigError(f"preset: unknown preset {name!r}; known: {', '.join(PRESETS)}")
        _check_keys(overrides)
        values = {**PRESETS[name], "num_inputs": num_inputs, "num_outputs": num_outputs, **overrides}
        return cls(**_coerce_all(values))


_FIELDS = {f.name: f for f in dataclasses.fields(NEATConfig)}
_PROBABILITIES = (
    "activation_mutate_rate", "bias_mutate_rate", "bias_replace_rate", "response_mutate_rate",
    "response_replace_rate", "weight_mutate_genome_prob", "weight_mutate_rate", "weight_replace_rate",
    "node_add_prob", "conn_add_prob", "node_delete_prob", "conn_delete_prob", "enabled_mutate_rate",
    "mutate_only_prob", "mate_only_prob", "interspecies_mating_rate",
    "crossover_disable_prob",
)
_NON_NEGATIVE = (
    "bias_init_stdev", "bias_mutate_power", "response_init_stdev", "response_mutate_power",
    "weight_init_stdev", "weight_mutate_power", "compatibility_excess_coefficient",
    "compatibility_disjoint_coefficient", "compatibility_weight_coefficient",
    "compatibility_normalize_min_genes", "target_num_species", "compatibility_threshold_step",
    "species_elitism", "elitism", "elitism_min_species_size", "initial_node_capacity",
    "initial_conn_capacity", "max_node_capacity", "max_conn_capacity", "depth_capacity", "refine_every",
    "population_stagnation",
)
_CHOICES = {
    "initial_connection": ("full",),
    "bias_init_type": ("gaussian", "uniform"),
    "response_init_type": ("gaussian", "uniform"),
    "weight_init_type": ("gaussian", "uniform"),
    "bias_mutate_type": ("gaussian", "uniform"),
    "response_mutate_type": ("gaussian", "uniform"),
    "weight_mutate_type": ("gaussian", "uniform"),
    "species_fitness_func": ("max", "mean"),
    "fitness_offset": ("zero", "min"),
    "crossover_tie_genes": ("union", "smaller", "either"),
    "crossover_enabled_rule": ("paper", "neat-python"),
    "innovation_scope": ("run", "generation"),
    "conn_add_pair": ("admissible", "random"),
    "offspring_allocation": ("proportional", "neat-python"),
    "mutation_order": ("attributes_first", "neat-python"),
    "species_representative": ("random", "champion"),
    "speciation": ("first_within", "neat-python"),
    "compatibility_distance": ("paper", "neat-python"),
    "refine_mode": ("lamarckian", "baldwinian"),
}


def _check_keys(values: dict) -> None:
    unknown = sorted(set(values) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown config key" + (f" (also unknown: {', '.join(unknown[1:])})"
                                                                  if len(unknown) > 1 else ""))


def _coerce(key: str, value):
    kind = _FIELDS[key].type
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if not (isinstance(value, float) and value.is_integer()):
                raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return int(value)
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if kind == "str | None":
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string or None, got {value!r}")
        return value or None
    if kind == "tuple[str, ...]":
        if isinstance(value, str) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
        return tuple(value)
    raise AssertionError(f"no coercion for {key}: {kind}")


def _coerce_all(values: dict) -> dict:
    return {key: _coerce(key, value) for key, value in values.items()}


def _validate(c: NEATConfig) -> None:
    for key in _FIELDS:
        value = getattr(c, key)
        if _coerce(key, value) != value:
            raise ConfigError(f"{key}: expected {_FIELDS[key].type}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")

    def require(ok: bool, key: str, what: str):
        if not ok:
            raise ConfigError(f"{key}: {what}, got {getattr(c, key)!r}")

    require(c.num_inputs >= 1, "num_inputs", "must be >= 1")
    require(c.num_outputs >= 1, "num_outputs", "must be >= 1")
    require(c.pop_size >= 2, "pop_size", "must be >= 2")
    for key in _PROBABILITIES:
        require(0.0 <= getattr(c, key) <= 1.0, key, "must be a probability in [0, 1]")
    for key in _NON_NEGATIVE:
        require(getattr(c, key) >= 0, key, "must be >= 0")
    for key, choices in _CHOICES.items():
        require(getattr(c, key) in choices, key, f"must be one of {', '.join(choices)}")
    for gene in ("bias", "response", "weight"):
        lo, hi = f"{gene}_min_value", f"{gene}_max_value"
        require(getattr(c, lo) <= getattr(c, hi), lo, f"must be <= {hi} ({getattr(c, hi)})")
        rate, replace = f"{gene}_mutate_rate", f"{gene}_replace_rate"
        require(getattr(c, rate) + getattr(c, replace) <= 1.0, replace,
                f"{rate} + {replace} must be <= 1")
    require(c.activation_default in ACTIVATION_NAMES, "activation_default",
            f"must be one of {', '.join(ACTIVATION_NAMES)}")
    require(len(c.activation_options) > 0, "activation_options", "must not be empty")
    for name in c.activation_options:
        require(name in ACTIVATION_NAMES, "activation_options", f"unknown activation {name!r}; known: "
                f"{', '.join(ACTIVATION_NAMES)}")
    require(c.output_activation is None or c.output_activation in ACTIVATION_NAMES, "output_activation",
            f"must be one of {', '.join(ACTIVATION_NAMES)}")
    require(c.compatibility_threshold > 0, "compatibility_threshold", "must be > 0")
    require(c.compatibility_threshold_min > 0, "compatibility_threshold_min", "must be > 0")
    require(c.max_stagnation >= 1, "max_stagnation", "must be >= 1")
    require(c.min_species_size >= 1, "min_species_size", "must be >= 1")
    require(c.min_species_size == 1 or c.offspring_allocation == "neat-python", "min_species_size",
            "applies to offspring_allocation = neat-python only (leave it at 1)")
    require(c.speciation == "first_within" or c.species_representative == "random", "species_representative",
            "must be random with speciation = neat-python (which chooses its own representatives)")
    require(c.compatibility_distance == "paper" or c.speciation == "neat-python", "compatibility_distance",
            "neat-python needs speciation = neat-python")
    require(c.innovation_scope == "run" or c.crossover_tie_genes != "union", "crossover_tie_genes",
            "must be smaller or either with innovation_scope = generation (a union of two parents' genes could "
            "hold one (in, out) pair twice)")
    require(c.compatibility_distance == "paper" or
            c.compatibility_excess_coefficient == c.compatibility_disjoint_coefficient,
            "compatibility_excess_coefficient", "must equal compatibility_disjoint_coefficient with "
            "compatibility_distance = neat-python (which counts every gene the other genome lacks alike)")
    require(c.compatibility_distance == "paper" or c.compatibility_normalize_min_genes == 0,
            "compatibility_normalize_min_genes", "must be 0 with compatibility_distance = neat-python (which "
            "divides by the larger gene count always)")
    require(0.0 < c.survival_threshold <= 1.0, "survival_threshold", "must be in (0, 1]")
    require(c.refine_steps >= 1, "refine_steps", "must be >= 1")
    require(c.refine_learning_rate > 0, "refine_learning_rate", "must be > 0")
    require(c.refine_top >= 1, "refine_top", "must be >= 1")
    require(c.refine_clip_norm >= 0, "refine_clip_norm", "must be >= 0 (0: no clipping)")
    require(c.feed_forward or c.refine_every == 0, "refine_every",
            "must be 0 with feed_forward = false (gradient refinement is for feed-forward networks)")
    for kind, needed in (("node", c.num_fixed_nodes), ("conn", c.num_initial_conns)):
        initial, maximum = f"initial_{kind}_capacity", f"max_{kind}_capacity"
        require(getattr(c, initial) == 0 or getattr(c, initial) >= needed, initial,
                f"must be 0 (automatic) or >= {needed}, the initial genome's {kind} genes")
        require(getattr(c, maximum) == 0 or getattr(c, maximum) >= max(needed, getattr(c, initial)), maximum,
                f"must be 0 (unlimited) or >= the initial {kind} capacity")


# The NEAT paper's settings (Stanley & Miikkulainen 2002, section 4.1 and the XOR experiment).
_PAPER = dict(
    pop_size=150,
    bias_node=True,
    activation_default="steep_sigmoid",
    activation_options=("steep_sigmoid",),
    activation_mutate_rate=0.0,
    bias_init_stdev=0.0, bias_mutate_rate=0.0, bias_replace_rate=0.0,
    response_init_mean=1.0, response_init_stdev=0.0, response_mutate_rate=0.0, response_replace_rate=0.0,
    weight_mutate_genome_prob=0.8,
    weight_mutate_rate=0.9,
    weight_replace_rate=0.1,
    node_add_prob=0.03,
    conn_add_prob=0.05,
    enabled_mutate_rate=0.0,
    mutate_only_prob=0.25,
    interspecies_mating_rate=0.001,
    crossover_disable_prob=0.75,
    compatibility_threshold=1.5,  # the paper's 3.0 measured worse here (PAPER_OPEN_CHOICES, docs/xor_ablations.md)
    compatibility_excess_coefficient=1.0,
    compatibility_disjoint_coefficient=1.0,
    compatibility_weight_coefficient=0.4,
    compatibility_normalize_min_genes=20,
    target_num_species=0,
    max_stagnation=15,
    species_fitness_func="max",
    elitism=1,
    elitism_min_species_size=6,
    fitness_offset="zero",
    # Values the paper leaves open (see PAPER_OPEN_CHOICES).
    weight_mutate_type="uniform",
    weight_mutate_power=3.5,
    weight_init_type="uniform",
    weight_init_mean=0.0,
    weight_init_stdev=0.5,
    weight_min_value=-8.0,
    weight_max_value=8.0,
    node_add_split_bias=False,
    species_elitism=2,
    survival_threshold=0.2,
)

PAPER_OPEN_CHOICES = {
    "weight_mutate_type / weight_mutate_power": "uniform on [-3.5, 3.5] (standard deviation 2): the paper says "
                                                "'uniformly perturbed' but gives no size; on XOR (criterion "
                                                "of the paper, 20-100 seeds each) Gaussian steps of 0.5-4 and "
                                                "uniform steps of 1-3.5 were tried, standard deviation about 2 "
                                                "was best",
    "weight_init_type / weight_init_stdev": "uniform on [-1, 1] (new connections too): the paper only says "
                                            "'random weights'; [-1, 1] is what Stanley's reference NEAT code "
                                            "uses",
    "weight_min_value / weight_max_value": "-8 / 8: the paper gives no range; the reference NEAT code caps "
                                           "weights at 8 (with the 4.9 slope this already saturates)",
    "node_add_split_bias": "false: a connection from the bias node is not split (a hidden node fed by the "
                           "bias alone is a constant), as in the reference NEAT code; on XOR (40 seeds) the "
                           "mean fell from 47.5 to 39.9 generations",
    "survival_threshold": "0.2: the paper removes 'the lowest performing members'; 20 % is the common "
                          "choice (docs/neat_reference.md §1, neat-python's default; 0.1 and 0.4 were "
                          "worse on XOR)",
    "species_elitism": "2: the paper does not say what keeps the population alive when every species "
                       "stagnates; the two best species are protected",
    "compatibility_threshold": "1.5, not the paper's 3.0 (a deviation, not an open choice): with 3.0 an "
                               "add-node child (2 new genes, distance 2 + 0.4 W) mostly stays in its parent's "
                               "species, and on XOR (criterion of the paper, pop 150) 3.0 averaged 37-42 "
                               "generations with 4.0 hidden nodes in the winners; 1.0 / 1.5 / 2.0 / 2.5 / 3.0 / 4.0 "
                               "were measured (docs/xor_ablations.md) and 1.5 was best (30.8 generations and 2.7 hidden "
                               "nodes on the 60 tuning seeds; 34.0 and 3.2 on 100 fresh seeds, no failure)",
    "single_structural_mutation / mutate_attributes_with_structure / mate_only_prob / crossover_tie_genes / "
    "species_representative":
        "off / on / 0 / union / random (the paper's text, neat-python-like): Stanley's reference code allows one "
        "structural mutation per offspring and then no weight mutation, leaves 20 % of crossover children "
        "unmutated, gives equally fit parents' extra genes from the smaller parent only and compares with "
        "each species' champion; on XOR (30-60 seeds each) none of these, alone or together, made the "
        "generations or the winners' size better beyond the seed noise (docs/xor_ablations.md), so the preset "
        "keeps the simpler rules",
}

# neat-python's stock XOR example config (examples/xor/config-feedforward), with neat-python 2.0's rules: its
# deletions, its drawn pair for a new connection, its choice of one parent's genes on a fitness tie, its
# offspring allocation, its order of mutations, its speciation and distance, its splitting of disabled
# connections, its new nodes' zero bias and ids, its innovation numbers of one generation, its crossover of
# the enabled flags and its sigmoid. The difference that remains: its random streams are Python's.
_NEAT_PYTHON = dict(
    pop_size=150,
    bias_node=False,
    activation_default="neat_python_sigmoid",
    activation_options=("neat_python_sigmoid",),
    activation_mutate_rate=0.0,
    bias_init_mean=0.0, bias_init_stdev=1.0, bias_min_value=-30.0, bias_max_value=30.0,
    bias_mutate_power=0.5, bias_mutate_rate=0.7, bias_replace_rate=0.1,
    response_init_mean=1.0, response_init_stdev=0.0, response_mutate_rate=0.0, response_replace_rate=0.0,
    weight_init_mean=0.0, weight_init_stdev=1.0, weight_min_value=-30.0, weight_max_value=30.0,
    weight_mutate_power=0.5, weight_mutate_genome_prob=1.0, weight_mutate_rate=0.8, weight_replace_rate=0.1,
    conn_add_prob=0.5,
    conn_add_pair="random",
    node_add_prob=0.2,
    conn_delete_prob=0.5,
    node_delete_prob=0.2,
    crossover_tie_genes="either",
    node_add_split_disabled=True,
    node_add_zero_bias=True,
    node_add_new_ids=True,
    innovation_scope="generation",
    mutation_order="neat-python",
    speciation="neat-python",
    compatibility_distance="neat-python",
    enabled_mutate_rate=0.01,
    mutate_only_prob=0.0,
    interspecies_mating_rate=0.0,
    crossover_disable_prob=0.75,
    crossover_enabled_rule="neat-python",
    compatibility_threshold=3.0,
    compatibility_excess_coefficient=1.0,
    compatibility_disjoint_coefficient=1.0,
    compatibility_weight_coefficient=0.5,
    compatibility_normalize_min_genes=0,
    max_stagnation=20,
    species_elitism=2,
    species_fitness_func="max",
    elitism=2,
    elitism_min_species_size=0,
    survival_threshold=0.2,
    fitness_offset="min",
    offspring_allocation="neat-python",
    min_species_size=1,
)

PRESETS = {"paper": _PAPER, "neat-python": _NEAT_PYTHON}
