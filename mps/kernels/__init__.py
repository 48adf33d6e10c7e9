"""Numba kernels of the MPS core (the grid references have kernels of their own)."""

# Numba threading for the row-parallel kernels (prange loops). Off: on the shared
# 2-core machine (load average 5-7 from other jobs) the parallel build measured
# 0.40 s per hot_blob step at N = 2500 against 0.086 s serial (wall, 2026-12-14),
# and its cold compile took 44 s. Re-measured at load 1.6-1.8 (hot_blob N = 40,000, 5 steps
# x 4 rounds, 1 and 2 threads alternately in one process via numba.set_num_threads,
# 2026-12-14): wall 252 ms per step at 1 thread, 270 ms at 2 (CPU 251 and 281 ms). The
# heaviest kernels (the symmetric search, pressure_system, laplacian_rows) have no prange
# loop, so at most the correction and the mirror search could gain. On an idle machine
# (load 0.4, 2026-12-17; hot_blob to t = 0.005, best preset, jittered lattice, two runs
# each): the parallel build at N = 10,000 took 38.2 / 32.7 s wall at 1 thread and 32.4 /
# 28.6 s at 2 (CPU 44-49 s), 14 % less wall for 1.4x the CPU; at N = 2,500 7.1-7.4 s
# against 5.2-7.0 s. Two runs side by side at 1 thread each finish more work per hour on
# 2 cores than one run at 2 threads, so the executor runs one process per core at 1 thread.
PARALLEL = False
