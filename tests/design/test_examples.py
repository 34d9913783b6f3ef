"""The bundled example assemblies are the mechanism library's defaults, kept in one copy each."""

from pathlib import Path

import numpy as np
import pytest

from mechhw.design import mechanisms as M
from mechhw.design.solver import simulate
from mechhw.files.assembly import load_assembly

REPO = Path(__file__).resolve().parents[2]


def test_the_shipped_and_the_config_fourbar_are_one_file():
    assert (REPO / "configs/examples/fourbar.toml").samefile(REPO / "mechhw/examples/fourbar.toml")


@pytest.mark.parametrize("example,name", [("fourbar", "fourbar"), ("jansen", "jansen"),
                                          ("crank_slider", "crank_slider"), ("geared_fivebar", "geared_fivebar_r-1")])
def test_example_masses_and_points_are_the_library_defaults(example, name):
    """Masses, centres of mass and inertias follow the library's rule (PLA bars of
    ``LINK_MASS_PER_MM``), not numbers typed into one copy of a file."""
    got = load_assembly(REPO / "configs" / "examples" / f"{example}.toml")
    want = M.get(name).build(M.get(name).default)
    assert [c.name for c in got.components] == [c.name for c in want.components]
    for c0, c1 in zip(got.components, want.components):
        assert c0.mass == pytest.approx(c1.mass, rel=1e-12, abs=0)
        np.testing.assert_allclose(c0.centre_of_mass(), c1.centre_of_mass(), atol=1e-9)
        np.testing.assert_allclose(c0.inertia if c0.inertia is not None else 0, c1.inertia if c1.inertia is not None else 0,
                                   rtol=1e-12)
        for k in c1.points:
            np.testing.assert_allclose(c0.points[k], c1.points[k], atol=1e-9)
    np.testing.assert_allclose(got.gravity, want.gravity)
    t = np.arange(36) / 36
    np.testing.assert_allclose(simulate(got, phases=t).marker("P"), M.get(name).trace(M.get(name).default, t), atol=1e-6)
