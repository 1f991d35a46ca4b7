"""Exploratory studies behind the recommended settings of `experiments` (small, runnable scripts)."""
