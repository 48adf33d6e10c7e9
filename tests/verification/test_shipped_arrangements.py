"""Every shipped relaxed arrangement (mps/data/relaxed_*.nc): it loads for its count and box,
holds exactly N fluid particles inside the box, none closer than a stated fraction of l0
to another, says how it was made, and reproduces the statistics recorded beside it."""

import json
import re

import numpy as np
import pytest
from scipy.spatial import cKDTree

from comparisons.arrangement_statistics import (
    MIN_DISTANCE_FRACTION,
    arrangement_record,
    statistics_record_path,
)
from mps import relaxed
from mps.arrangements import resolve
from mps.io import read_run
from mps.options import MPSOptions
from mps.scene import load_scene

SHIPPED = sorted(relaxed.PACKAGE_DATA.glob("relaxed_*.nc"))


def test_the_studies_counts_are_shipped():
    counts = {int(re.search(r"_N(\d+)\.nc$", p.name).group(1)) for p in SHIPPED}
    assert {625, 2500, 10000} <= counts


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_a_shipped_arrangement_is_what_its_name_and_record_say(path):
    Lx, Ly, n = re.match(r"relaxed_([\d.]+)x([\d.]+)_N(\d+)\.nc$", path.name).groups()
    Lx, Ly, n = float(Lx), float(Ly), int(n)
    scene = load_scene("hot_blob", [f"domain.Lx={Lx}", f"domain.Ly={Ly}"])
    arrangement = resolve(scene, MPSOptions(particles=n, arrangement="relaxed"))
    x, y = arrangement.x, arrangement.y
    assert x.size == n
    assert np.all((x > 0.0) & (x < Lx) & (y > 0.0) & (y < Ly))
    closest = cKDTree(np.column_stack([x, y])).query(np.column_stack([x, y]), k=2)[0][:, 1]
    assert closest.min() > MIN_DISTANCE_FRACTION * arrangement.l0
    attrs = read_run(path).attrs
    assert attrs["relaxed_command"].startswith(f"mpsbench arrangement relaxed --particles {n}")
    assert attrs["code_version"] and attrs["scene"] and attrs["options"]
    recorded = json.loads(statistics_record_path(path).read_text())
    measured = arrangement_record(path)
    assert set(measured) == set(recorded)
    for key, value in recorded.items():
        # Deterministic measures of fixed positions: equal up to summation order.
        assert measured[key] == pytest.approx(value, rel=1e-10, abs=1e-14), key
