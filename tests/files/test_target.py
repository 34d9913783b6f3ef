"""Target curve files: SVG through svgelements (transforms, arcs, relative commands, units,
viewBox) against closed-form curves; CSV x,y[,phase]."""

import numpy as np
import pytest

from mechhw.errors import InputError
from mechhw.files import target as T

INKSCAPE = """<?xml version="1.0" encoding="UTF-8" standalone="no"?>
<svg width="210mm" height="297mm" viewBox="0 0 105 148.5" version="1.1" id="svg1"
   xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape"
   xmlns:sodipodi="http://sodipodi.sourceforge.net/DTD/sodipodi-0.dtd"
   xmlns="http://www.w3.org/2000/svg" xmlns:svg="http://www.w3.org/2000/svg">
  <sodipodi:namedview id="namedview1" pagecolor="#ffffff" inkscape:document-units="mm"/>
  <defs id="defs1"><path id="unused" d="M 0,0 L 100,100"/></defs>
  <g inkscape:label="Layer 1" inkscape:groupmode="layer" id="layer1" transform="translate(20,10) scale(2)">
    <g id="g2" transform="rotate(30)">
      <path style="fill:none;stroke:#000000;stroke-width:0.264583"
         d="m 10,0 a 10,5 0 0 1 -20,0 a 10,5 0 0 1 20,0 z" id="path1"/>
    </g>
  </g>
  <path id="path2" style="fill:none;stroke:#000000" d="M 0,0 L 5,5 L 0,5 Z"/>
</svg>
"""


def test_inkscape_file_nested_transforms_arcs_units_match_the_closed_form_ellipse():
    t = T.parse_svg(INKSCAPE, "leg.svg")
    assert t.path == "<path id='path1'>, the first of 2 shapes (2 paths)"  # <defs> are not drawn
    assert t.points.shape == (T.SVG_POINTS, 2) and not t.timing
    # closed form: viewBox 105 user units on 210 mm -> 2 mm per unit; the ellipse (10, 5)
    # about the origin, turned 30 deg, scaled 2, moved by (20, 10); then y up.
    q = t.points * np.array([1.0, -1.0]) / 2.0  # back to user units, y down
    q = (q - [20.0, 10.0]) / 2.0
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    local = q @ np.array([[c, -s], [s, c]])  # rotate by -30 deg: q R(30), rows are points
    f = (local[:, 0] / 10.0) ** 2 + (local[:, 1] / 5.0) ** 2
    assert np.abs(f - 1.0).max() < 1e-3  # on the ellipse up to the chords of 128 samples per arc
    # centre: the ellipse's centre (20, 10) user units -> (40, -20) mm; resampled evenly in arc
    # length, opposite points pair up exactly
    np.testing.assert_allclose(t.points.mean(axis=0), [40.0, -20.0], atol=1e-6)
    # the 64 points are evenly spaced in arc length
    seg = np.linalg.norm(np.diff(np.vstack([t.points, t.points[:1]]), axis=0), axis=1)
    assert seg.max() / seg.min() < 1.01
    a, b = 40.0, 20.0  # semi-axes in mm; Ramanujan's perimeter, inscribed 64-gon is shorter
    h = ((a - b) / (a + b)) ** 2
    perim = np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))
    assert 0.998 * perim < seg.sum() < perim


def test_relative_commands_and_inches_give_the_exact_rectangle():
    svg = ('<svg xmlns="http://www.w3.org/2000/svg" width="4in" height="4in" viewBox="0 0 100 100">'
           '<path d="m 10,10 h 30 v 20 h -30 z"/></svg>')
    t = T.parse_svg(svg, "r.svg")
    k = 4 * 25.4 / 100  # mm per user unit
    x, y = t.points[:, 0] / k, -t.points[:, 1] / k
    np.testing.assert_allclose([x.min(), x.max(), y.min(), y.max()], [10, 40, 10, 30], atol=1e-9)
    on_side = np.minimum(np.minimum(abs(x - 10), abs(x - 40)), np.minimum(abs(y - 10), abs(y - 30)))
    assert on_side.max() < 1e-9
    assert t.path == "<path>"


def test_unitless_user_units_are_mm_and_shapes_are_read():
    svg = ('<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100">'
           '<g transform="translate(5 7)"><circle cx="10" cy="0" r="4"/></g></svg>')
    t = T.parse_svg(svg, "c.svg")
    r = np.linalg.norm(t.points - [15.0, -7.0], axis=1)
    assert abs(r - 4.0).max() < 4.0 * (1 - np.cos(np.pi / 128)) + 1e-9  # chord sagitta bound
    assert t.path == "<circle>"


def test_several_subpaths_take_the_first():
    d = "M 0 0 L 10 0 L 10 10 L 5 15 L 0 10 L 0 5 Z M 50 50 L 60 50 L 60 60 Z"
    raw = T.parse_svg_path(d)
    assert raw.max() <= 15.0 and len(raw) == 6


def test_csv_with_phase_keeps_points_and_phases():
    rows = ["x,y,phase"] + [f"{np.cos(2 * np.pi * k / 8):.9f},{np.sin(2 * np.pi * k / 8):.9f},{k / 8}"
                            for k in range(8)]
    t = T.parse_csv("\n".join(rows) + "\n# a comment\n", "c.csv")
    np.testing.assert_allclose(t.phases, np.arange(8) / 8)
    np.testing.assert_allclose(np.hypot(*t.points.T), 1.0, atol=1e-9)
    assert t.timing and t.path is None


@pytest.mark.parametrize("svg, field", [
    ("<svg xmlns='http://www.w3.org/2000/svg'><path d='M 0 0 L 5 5 X'/></svg>", "path d"),
    ("<svg xmlns='http://www.w3.org/2000/svg'><g/></svg>", "path"),
    ("<svg><path d='M 0 0", "line 1"),
    ("<svg xmlns='http://www.w3.org/2000/svg'><path d='M 1 1 L 1 1 L 1 1 L 1 1 L 1 1 L 1 1 L 1 1'/></svg>",
     "points"),
    ("<svg xmlns='http://www.w3.org/2000/svg'><path d='M 1 1 l 0 0 z'/></svg>", "points"),
])
def test_bad_svg_names_the_field(svg, field):
    with pytest.raises(InputError) as e:
        T.parse_svg(svg, "bad.svg")
    assert e.value.file == "bad.svg" and e.value.field == field
