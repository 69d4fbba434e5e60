"""Named parts of an array (streamest/parts.py): one table, and every side indexes by it."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.parts import Parts


def table() -> Parts:
    return Parts((("rate", 3, "rad/s"), ("speed", 1, "rad/s"), ("drift", 3, "N m/s")), "Example")


def test_starts_slices_and_width_follow_the_table():
    t = table()
    assert t.width == 7 and t.names == ("rate", "speed", "drift")
    assert [t.start(n) for n in t.names] == [0, 3, 4]
    assert t.slice("drift") == slice(4, 7)


def test_pack_puts_each_part_in_its_place_and_views_read_it_back():
    t = table()
    rate, speed, drift = np.arange(6.0).reshape(2, 3), np.array([7.0, 8.0]), np.full((2, 3), -1.0)
    a = t.pack({"rate": rate, "speed": speed, "drift": drift}, 2)
    np.testing.assert_array_equal(a, np.column_stack([rate, speed, drift]))
    v = t.view(a, squeeze=True)
    np.testing.assert_array_equal(v.rate, rate)
    np.testing.assert_array_equal(v.speed, speed)
    np.testing.assert_array_equal(t.of(a, "drift"), drift)
    np.testing.assert_array_equal(t.row(a.T, "speed", axis=0), speed)


def test_a_missing_part_is_zero_with_a_fill_and_an_error_without():
    t = table()
    a = t.pack({"speed": np.ones(4)}, 4, fill=0.0)
    assert a.shape == (4, 7) and a[:, 3].tolist() == [1.0] * 4 and not a[:, [0, 1, 2, 4, 5, 6]].any()
    with pytest.raises(KeyError, match="no values for part 'rate'"):
        t.pack({"speed": np.ones(4)}, 4)
    with pytest.raises(KeyError, match="no part 'spead'.*rate, speed, drift"):
        t.pack({"spead": np.ones(4)}, 4, fill=0.0)


def test_an_array_of_the_wrong_width_is_refused_by_name():
    with pytest.raises(ValueError, match="Example: an array of shape \\(2, 6\\) does not hold its 7"):
        table().of(np.zeros((2, 6)), "rate")


def test_a_name_given_twice_is_refused():
    with pytest.raises(ValueError, match="named twice"):
        Parts((("a", 1), ("a", 2)))
