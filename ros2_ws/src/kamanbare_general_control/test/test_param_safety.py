"""Live parameter changes refused in the states where they are unsafe (param_safety, ROS-free)."""

import pytest

from kamanbare_general_control.param_safety import FEED_LIMIT, check_feed, unsafe_change

BARK = {'surface': 'bark', 'leg_mapping': 'foot', 'surface_radius': 0.0, 'min_grips': 3}
GROUND = {'surface': 'ground', 'leg_mapping': 'paper', 'surface_radius': 0.0, 'min_grips': 3}


@pytest.mark.parametrize('change', [{'surface': 'ground'}, {'leg_mapping': 'paper'}, {'surface_radius': 0.25}])
def test_surface_and_mapping_refused_while_gripped_on_bark(change):
    why = unsafe_change(change, BARK, gripping=4)
    assert why is not None and list(change)[0] in why and 'grip' in why
    assert unsafe_change(change, BARK, gripping=0) is None      # no claw gripping: allowed


def test_the_same_value_again_is_no_change():
    assert unsafe_change({'surface': 'bark', 'leg_mapping': 'foot'}, BARK, gripping=4) is None


def test_ground_to_bark_on_the_ground_is_allowed():
    assert unsafe_change({'surface': 'bark', 'leg_mapping': 'foot'}, GROUND, gripping=0) is None


@pytest.mark.parametrize('n', [0, 1, 2])
def test_min_grips_below_three_refused_on_bark(n):
    assert 'min_grips' in unsafe_change({'min_grips': n}, BARK, gripping=0)
    assert 'min_grips' in unsafe_change({'surface': 'bark', 'leg_mapping': 'foot'}, {**GROUND, 'min_grips': n}, 0)
    assert unsafe_change({'min_grips': n}, GROUND, gripping=0) is None


@pytest.mark.parametrize('feed, ok', [([0.0] * 8, True), ([FEED_LIMIT] * 8, True), ([-FEED_LIMIT] * 8, True),
                                      ([1e308] * 8, False), ([float('nan')] * 8, False), ([0.0] * 7, False),
                                      ([float('inf')] + [0.0] * 7, False), ([10 ** 400] + [0.0] * 7, False),
                                      (['x'] + [0.0] * 7, False)])
def test_feed_bounded(feed, ok):
    assert (check_feed(feed) is None) == ok
    assert (unsafe_change({'feed': feed}, GROUND, 0) is None) == ok
