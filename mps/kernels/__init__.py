"""Numba kernels of the MPS core (the grid references have kernels of their own)."""

# Numba threading for the row-parallel kernels (prange loops). Off: on the shared
# 2-core machine (load average 5-7 from other jobs) the parallel build measured
# 0.40 s per hot_blob step at N = 2500 against 0.086 s serial (wall, 2026-12-14),
# and its cold compile took 44 s. Re-measured at load 1.6-1.8 (hot_blob N = 40,000, 5 steps
# x 4 rounds, 1 and 2 threads alternately in one process via numba.set_num_threads,
# 2026-12-14): wall 252 ms per step at 1 thread, 270 ms at 2 (CPU 251 and 281 ms). The
# heaviest kernels (the symmetric search, pressure_system, laplacian_rows) have no prange
# loop, so at most the correction and the mirror search could gain.
PARALLEL = False
