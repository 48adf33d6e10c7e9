"""Numba kernels: the only package of mpsbench that imports numba."""

# Numba threading for the row-parallel kernels (prange loops). Off: on the shared
# 2-core machine (load average 5-7 from other jobs) the parallel build measured
# 0.40 s per hot_blob step at N = 2500 against 0.086 s serial (wall, 2026-12-14),
# and its cold compile took 44 s. Not re-measured on an idle machine.
PARALLEL = False
