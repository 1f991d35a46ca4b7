"""Tolerance for comparing the same networks evaluated by programs of other shapes.

XLA promises bit equality only for the same program (same shapes) on the same device. Another population
size, device count, shard size or batch composition is another program, which may take another dot kernel
and so another summation order (on CPUs with AVX-512 small and large products differ). Every pre-activation
in these tests is a float32 sum of at most a few dozen terms of magnitude below 10, so a reordering moves it
by a few units in the last place of ~10 (float32 eps 1.2e-7, so ~1e-6), and the steepened sigmoid's slope
(at most 4.9 / 4 = 1.23) keeps an output's change at that size. Seen on an AVX-512 Xeon: 2.4e-7.
"""

SHAPE_ATOL = 4e-6
