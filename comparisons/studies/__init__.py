"""The studies: each module comparisons.studies.<name> has `run_study(settings)`.

STUDY_NAMES is the one list of them, in the report's order, read by the command line
(`mpsbench study NAME`) and by the report (`make compare`).
"""

STUDY_NAMES = (
    "arrangement",
    "heavy_layer",
    "composition",
    "convergence",
    "pareto",
    "stability",
    "variants",
)
