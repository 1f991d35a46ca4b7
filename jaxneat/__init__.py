"""jaxneat: NEAT (Stanley & Miikkulainen 2002) with padded genome arrays and whole-population JAX evaluation."""
