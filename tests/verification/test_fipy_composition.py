"""The composition C of the FiPy reference, carried by FiPy's own convection terms.

FiPy's explicit fipy.VanLeerConvectionTerm (one limited Lax-Wendroff step, the
monotonised-central limiter) and the projection solver's MUSCL-MC with SSP-RK3 are two
independent TVD schemes: they agree on C up to their different smearing of the
interface, O(dx). Every bound is the measured value (this machine) times a stated margin.
"""

from __future__ import annotations

import numpy as np

from mps.scene import load_scene
from reference.fipy_solver import import_fipy, run_fipy
from reference.fipy_solver.composition import FipyComposition
from reference.projection import run_projection


def _stream_function_faces(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Face velocities of psi = sin^2(pi x) sin^2(pi y) / pi on an n x n unit box.

    Differences of psi at the cell corners: the discrete divergence vanishes to
    round-off (1.8e-15 at n = 32) and the wall faces carry no flow.
    """
    corners = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(corners, corners)
    psi = np.sin(np.pi * X) ** 2 * np.sin(np.pi * Y) ** 2 / np.pi
    h = 1.0 / n
    return np.diff(psi, axis=0) / h, -np.diff(psi, axis=1) / h


def _stir_layer(limiter: str, n: int = 32, steps: int = 60) -> tuple[np.ndarray, np.ndarray]:
    fipy = import_fipy()
    h = 1.0 / n
    fx, fy = _stream_function_faces(n)
    centres = (np.arange(n) + 0.5) * h
    _, Yc = np.meshgrid(centres, centres)
    C0 = (Yc < 0.4).astype(float)
    transport = FipyComposition(fipy.Grid2D(dx=h, dy=h, nx=n, ny=n), C0, limiter)
    dt = 0.5 / (np.abs(fx).max() / h + np.abs(fy).max() / h)  # Courant number 0.5
    with np.errstate(under="ignore"):  # C of nearly pure cells underflows to zero
        for _ in range(steps):
            C = transport.step(fx, fy, dt)
    return C0, C


def test_fipy_terms_are_bounded_and_conservative_in_a_divergence_free_vortex():
    """A layer C = 1 in y < 0.4 stirred by one vortex for 60 steps at Courant number 0.5.

    With face velocities divergence-free to round-off, FiPy's terms alone: measured max
    C = 1 exactly, min C > 0 (7.9e-101 van Leer, 9.0e-34 upwind), the integral of C
    unchanged (0 to the last bit); mixed area (0.05 < C < 0.95) 0.1465 with the van Leer
    term, 0.3447 with upwind.
    Bounds: [0, 1] to 1e-14, the integral to 1e-14 (round-off), the TVD mixed area at
    most 0.6 of upwind's.
    """
    spreads = {}
    for limiter in ("van_leer", "upwind"):
        C0, C = _stir_layer(limiter)
        drift = abs(C.sum() - C0.sum()) / C0.sum()
        spreads[limiter] = np.count_nonzero((C > 0.05) & (C < 0.95)) / C.size
        print(f"{limiter}: C in [{C.min():.3e}, 1 {C.max() - 1:+.3e}], drift {drift:.3e}, "
              f"mixed area {spreads[limiter]:.4f}")  # fmt: skip
        assert C.min() >= -1e-14 and C.max() <= 1.0 + 1e-14
        assert drift < 1e-14
    assert 0.0 < spreads["van_leer"] < 0.6 * spreads["upwind"]


def test_heavy_layer_composition_bounded_conserved_and_close_to_projection():
    """heavy_layer at 32 x 32 to t = 0.1 (111 steps; convection has set in, KE ~ 200).

    Measured: max C over the run 1 + 4.4e-13 (the coupled face velocities are
    divergence-free only to round-off, 1.1e-13 at the end, and a pure C = 1 cell
    changes by dt div u), min C = 0 (never negative), integral of C unchanged to 1.5e-16.
    L1 difference of C from the projection solver's (integral of |C_fipy - C_proj|)
    9.74e-4 at t = 0.1 (2.25e-5 at t = 0.075), against 4.83e-2 by which C itself moved
    from its initial state: the two TVD schemes place the interface within 2 % of its
    displacement, O(dx) at the interface (dx = 1/32). Bounds: [0, 1] to 1e-12, the
    integral to 1e-13, L1 at t = 0.1 below 1.5 x measured (1.5e-3), and C must have
    moved at least 30 times that. With the balanced-force coupling (2026-12-18): max C
    1 + 3.8e-13, integral unchanged (0), L1 8.35e-4, C moved 4.87e-2.
    """
    scene = load_scene("heavy_layer", ["time.end=0.1", "time.outputs=[0.0, 0.1]"])
    fipy = run_fipy(scene, 32, progress=False)
    projection = run_projection(scene, 32, progress=False)
    C = fipy.C.values
    total = C.sum(axis=(1, 2))
    drift = float(np.max(np.abs(total - total[0])) / total[0])
    cell = (1.0 / 32) ** 2
    l1 = float(np.abs(C[-1] - projection.C.values[-1]).sum() * cell)
    moved = float(np.abs(C[-1] - C[0]).sum() * cell)
    high = float(fipy.composition_max.max())
    print(f"C in [{C.min():.3e}, 1 {high - 1:+.3e}], drift {drift:.3e}, L1 vs projection "
          f"{l1:.4e}, C moved {moved:.4e}")  # fmt: skip
    assert C.min() >= -1e-12 and high <= 1.0 + 1e-12
    assert drift < 1e-13
    assert l1 < 1.5e-3
    assert moved > 30.0 * 1.5e-3
    assert "VanLeerConvectionTerm" in fipy.attrs["composition_method"]
