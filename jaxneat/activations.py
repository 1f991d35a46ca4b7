"""Node activation functions, selectable per node by index.

The table order is part of the genome format (genomes store the index), so new functions are only ever
appended. ``steep_sigmoid`` is the steepened sigmoid of the NEAT paper (Stanley & Miikkulainen 2002,
1 / (1 + exp(-4.9 x))), ``neat_python_sigmoid`` neat-python's ``sigmoid``, 1 / (1 + exp(-5 x)). The others
are the plain textbook forms; where neat-python uses a scaled variant (its ``sigmoid``, its ``gauss``
exp(-5 x^2)) the name here means the plain form.
"""

import jax.numpy as jnp

def _logistic(x):
    # 0.5 * (1 + tanh(x / 2)) is the logistic function without overflow for large |x|.
    return 0.5 * (1.0 + jnp.tanh(0.5 * x))


ACTIVATIONS = (
    ("steep_sigmoid", lambda x: _logistic(4.9 * x)),
    ("sigmoid", _logistic),
    ("tanh", jnp.tanh),
    ("relu", lambda x: jnp.maximum(x, 0.0)),
    ("identity", lambda x: x),
    ("sin", jnp.sin),
    ("gauss", lambda x: jnp.exp(-jnp.square(x))),
    ("clamped", lambda x: jnp.clip(x, -1.0, 1.0)),
    ("abs", jnp.abs),
    ("neat_python_sigmoid", lambda x: _logistic(5.0 * x)),
)


ACTIVATION_NAMES = tuple(name for name, _ in ACTIVATIONS)
ACTIVATION_FUNCTIONS = tuple(fn for _, fn in ACTIVATIONS)


def activation_index(name: str) -> int:
    """Index of activation ``name`` in the table; a clear error for an unknown name."""
    try:
        return ACTIVATION_NAMES.index(name)
    except ValueError:
        raise ValueError(
            f"unknown activation {name!r}; known: {', '.join(ACTIVATION_NAMES)}"
        ) from None


def apply_activation(index, x, candidates=None):
    """Apply the activation with table index ``index`` (an int array broadcastable to ``x``) to ``x``.

    The functions of ``candidates`` (a static tuple of table indices, default all) are evaluated and the
    right one is selected, so this works on traced indices under ``jit``/``vmap``; an index outside
    ``candidates`` gets the last candidate. Callers that know the index statically can call
    ``ACTIVATION_FUNCTIONS[i]`` instead.
    """
    candidates = tuple(range(len(ACTIVATION_FUNCTIONS))) if candidates is None else tuple(candidates)
    index = jnp.asarray(index)
    out = ACTIVATION_FUNCTIONS[candidates[-1]](x)
    for i in candidates[:-1]:
        out = jnp.where(index == i, ACTIVATION_FUNCTIONS[i](x), out)
    return out
