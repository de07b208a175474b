"""TSK fuzzy inference on s."""

import pytest

from fuzzy_fl_controller.core.controller import PAPER_CENTERS
from fuzzy_fl_controller.core.fuzzy import activations, check_centers, infer


@pytest.mark.parametrize('s', [-1.0, -0.1, -0.07, -0.002, -0.001, 0.0, 0.0015, 0.05, 0.09,
                               0.1, 3.0])
def test_memberships_sum_to_one_and_at_most_two_fire(s):
    psi = activations(s, PAPER_CENTERS)
    assert sum(psi) == pytest.approx(1.0, abs=1e-15)
    assert all(0.0 <= p <= 1.0 for p in psi)
    assert sum(p > 0 for p in psi) <= 2


def test_sets_peak_at_their_centres_and_saturate_at_the_borders():
    for r, c in enumerate(PAPER_CENTERS):
        psi = activations(c, PAPER_CENTERS)
        assert psi[r] == 1.0
    assert activations(-5.0, PAPER_CENTERS)[0] == 1.0    # trapezoid, left border
    assert activations(5.0, PAPER_CENTERS)[-1] == 1.0    # trapezoid, right border


def test_triangles_are_linear_between_centres():
    psi = activations(0.026, PAPER_CENTERS)   # between 0.002 and 0.05
    w = (0.026 - 0.002) / (0.05 - 0.002)
    assert psi[3] == pytest.approx(1 - w)
    assert psi[4] == pytest.approx(w)


def test_output_is_weighted_average_of_rule_outputs():
    outputs = [-0.05, -0.04, -0.025, 0.025, 0.04, 0.05]
    assert infer(activations(0.0, PAPER_CENTERS), outputs) == pytest.approx(0.0, abs=1e-17)
    assert infer(activations(1.0, PAPER_CENTERS), outputs) == 0.05
    assert infer(activations(0.026, PAPER_CENTERS), outputs) == pytest.approx(0.0325)


def test_centre_validation():
    assert check_centers(PAPER_CENTERS)
    assert not check_centers([0.0])
    assert not check_centers([0.0, 0.1, 0.1])
    assert not check_centers([0.1, 0.0])
