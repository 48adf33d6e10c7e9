"""The analytic scenes of REFERENCE_VALUES.md section 2, declared once for every solver's tests.

Each test takes a base scene and changes only what it needs (time span, Ra, Pr, a wall),
through the same `--set`-style overrides users have: `scene_text("conduction",
"time.end=0.02")` returns the resolved TOML text.
"""

from __future__ import annotations

from mps.scene import loads_scene

BASES = {
    # 2.1: sin(pi x) sin(pi y) with T = 0 walls, no flow, decays as exp(-2 pi^2 t).
    "conduction": """
name = "conduction"
description = "REFERENCE_VALUES 2.1: sin(pi x) sin(pi y) decays as exp(-2 pi^2 t)"
[physics]
Ra = 0.0
Pr = 1.0
[walls.left]
temperature = 0.0
[walls.right]
temperature = 0.0
[walls.bottom]
temperature = 0.0
[walls.top]
temperature = 0.0
[initial.temperature]
profile = "sin_sin"
[time]
end = 0.05
outputs = [0.0, 0.05]
diagnostics_interval = 0.01
""",
    # 2.2: stable stratification theta = y is at rest with p = Pr Ra y^2 / 2 + const.
    "hydrostatic": """
name = "hydrostatic"
description = "REFERENCE_VALUES 2.2: theta = y is at rest with p = Pr Ra y^2 / 2 + const"
[physics]
Ra = 1.0e5
Pr = 1.0
[walls.left]
temperature = "insulated"
[walls.right]
temperature = "insulated"
[walls.bottom]
temperature = 0.0
[walls.top]
temperature = 1.0
[initial.temperature]
profile = "linear"
gradient = [0.0, 1.0]
[time]
end = 0.1
outputs = [0.0, 0.1]
diagnostics_interval = 0.01
""",
    # Section 3: the conductive state of the free-slip unit box with insulated sides plus
    # a small mode-(1, 1) perturbation, which grows above Ra_c = 8 pi^4 and decays below.
    "free_slip_onset": """
name = "free_slip_onset"
description = "REFERENCE_VALUES 3: mode (1, 1) on the conductive state, free-slip box"
[physics]
Ra = 2000.0
Pr = 1.0
[walls.left]
velocity = "free-slip"
temperature = "insulated"
[walls.right]
velocity = "free-slip"
temperature = "insulated"
[walls.bottom]
velocity = "free-slip"
temperature = 1.0
[walls.top]
velocity = "free-slip"
temperature = 0.0
[initial.temperature]
profile = "conductive"
[initial.perturbation]
amplitude = 1.0e-5
mode = [1, 1]
[time]
end = 0.4
outputs = [0.0, 0.4]
diagnostics_interval = 0.01
""",
}


def scene_text(name: str, *overrides: str) -> str:
    """The base scene `name` with `dotted.key=value` overrides, as resolved TOML text."""
    return loads_scene(BASES[name], list(overrides)).to_toml()
