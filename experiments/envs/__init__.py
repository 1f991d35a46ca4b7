"""Control environments as pure JAX functions (gymnax-style ``reset`` / ``step``) and their population
evaluators: ``double_pole`` (Wieland's double pole cart), ``pole_balancing`` (NEAT's benchmarks on it) and
``cart_pole`` (the single-pole ``CartPole-v1``, for the cart-pole bench where gymnax is not installed)."""
