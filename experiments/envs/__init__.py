"""Control environments as pure JAX functions (gymnax-style ``reset`` / ``step``) and their population
evaluators: ``double_pole`` (Wieland's double pole cart) and ``pole_balancing`` (NEAT's benchmarks on it)."""
