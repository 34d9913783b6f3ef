"""Print-profile TOML: defaults, round trip, and bad files named by file and field (exit 2)."""

import dataclasses

import pytest

from mechhw.design.printing import FIELD_DOCS, PrintProfile, circle_segments
from mechhw.errors import InputError
from mechhw.files.print_profile import load_print_profile, print_profile_from_dict, save_print_profile


def write(tmp_path, text, name="pla.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_omitted_fields_keep_the_documented_fdm_defaults(tmp_path):
    prof = load_print_profile(write(tmp_path, "format = 1\n"))
    assert prof == PrintProfile()
    # the documented FDM defaults (docs/print-profile.md)
    assert (prof.nozzle, prof.min_wall, prof.min_module, prof.pin_clearance) == (0.4, 0.8, 1.0, 0.2)
    assert prof.pin_hole_radius == pytest.approx(1.5 + 0.2, abs=0)


def test_values_are_read_in_mm(tmp_path):
    prof = load_print_profile(write(tmp_path, 'format = 1\nname = "resin"\nnozzle = 0.4\npin_clearance = 0.1\n'
                                              "arc_tolerance = 0.005\nlayer_gap = 2\n"))
    assert (prof.name, prof.pin_clearance, prof.arc_tolerance, prof.layer_gap) == ("resin", 0.1, 0.005, 2.0)


def test_save_then_load_gives_the_same_profile(tmp_path):
    prof = PrintProfile(name='my "PETG"', pin_clearance=0.25, link_thickness=4.0, backlash=0.0)
    path = tmp_path / "out.toml"
    save_print_profile(prof, path)
    assert load_print_profile(path) == prof
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind
    text = path.read_text()
    assert all(f"{f} = " in text for f in FIELD_DOCS)


@pytest.mark.parametrize("body, field", [
    ("pin_clearence = 0.2\n", "pin_clearence"),            # misspelt field
    ('pin_clearance = "0.2"\n', "pin_clearance"),          # not a number
    ("pin_clearance = -0.1\n", "pin_clearance"),           # negative
    ("nozzle = 0\n", "nozzle"),                            # zero
    ("pin_clearance = true\n", "pin_clearance"),           # boolean is not a number
    ("nan_field = 1\n", "nan_field"),
    ("min_wall = 0.3\n", "min_wall"),                      # thinner than the nozzle
    ("layer_gap = 0.9\n", "layer_gap"),                    # no room for a 0.8 mm head + 2 x 0.2
    ("cap_fit = 0.3\n", "cap_fit"),                        # looser than the links
    ("arc_tolerance = 0.1\n", "arc_tolerance"),            # coarser than a quarter of the clearance
    ('name = ""\n', "name"),
])
def test_bad_field_is_named_with_the_file(tmp_path, body, field):
    path = write(tmp_path, "format = 1\n" + body)
    with pytest.raises(InputError) as e:
        load_print_profile(path)
    assert e.value.exit_code == 2
    assert e.value.field == field
    assert str(e.value).startswith(f"{path}: {field}: ")


@pytest.mark.parametrize("text, field", [("", "format"), ("format = 2\n", "format"), ("format = true\n", "format")])
def test_format_must_be_1(tmp_path, text, field):
    with pytest.raises(InputError) as e:
        load_print_profile(write(tmp_path, text))
    assert e.value.field == field


def test_syntax_error_and_missing_file_name_the_file(tmp_path):
    with pytest.raises(InputError, match="TOML syntax error") as e:
        load_print_profile(write(tmp_path, "format = = 1\n"))
    assert e.value.file.endswith("pla.toml")
    with pytest.raises(InputError, match="no such file"):
        load_print_profile(tmp_path / "absent.toml")


def test_embedded_table_prefixes_its_fields():
    with pytest.raises(InputError) as e:
        print_profile_from_dict({"pin_diameter": -3}, "robot.toml", where="print", require_format=False)
    assert e.value.field == "print.pin_diameter" and e.value.file == "robot.toml"
    assert print_profile_from_dict({"backlash": 0.2}, "robot.toml", where="print",
                                   require_format=False) == dataclasses.replace(PrintProfile(), backlash=0.2)


def test_bad_profile_is_not_written(tmp_path):
    path = tmp_path / "bad.toml"
    with pytest.raises(InputError):
        save_print_profile(PrintProfile(layer_gap=0.1), path)
    assert not path.exists()


@pytest.mark.parametrize("r, tol", [(1.7, 0.01), (20.0, 0.01), (3.0, 0.05), (0.5, 0.001)])
def test_circle_segments_meet_the_sagitta_bound(r, tol):
    import math
    n = circle_segments(r, tol)
    assert r * (1 - math.cos(math.pi / n)) <= tol  # the polygon is within tol of the circle
    assert n % 4 == 0
    m = n - 4  # and the next coarser symmetric count would not be
    assert m < 8 or r * (1 - math.cos(math.pi / m)) > tol
