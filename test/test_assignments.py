"""NAME=VALUE settings of dataclass fields, shared by `epmf export --set` and `epmf sim --place`."""

import pytest

from epmf_ros.base.assignments import field_types, parse_assignments
from epmf_ros.base.errors import InputError
from epmf_ros.sim.cli import PLACEMENT_NAMES
from epmf_ros.sim.scene import Placement


def test_values_take_their_fields_types():
    types = field_types(Placement)
    values = parse_assignments(["riders=4", "group_size_max=5"], "--place", types)
    assert values == {"riders": 4.0, "group_size_max": 5}
    assert type(values["riders"]) is float and type(values["group_size_max"]) is int


def test_an_unknown_name_or_a_bad_value_is_one_line_naming_the_option():
    types = field_types(Placement)
    with pytest.raises(InputError, match=r"--place rider=2: expected NAME=VALUE with NAME one of riders, "):
        parse_assignments(["rider=2"], "--place", types)
    with pytest.raises(InputError, match=r"--place group_size_max=2.5: '2.5' is not a int"):
        parse_assignments(["group_size_max=2.5"], "--place", types)


def test_the_sim_help_lists_exactly_the_placement_fields():
    assert PLACEMENT_NAMES == tuple(field_types(Placement))
