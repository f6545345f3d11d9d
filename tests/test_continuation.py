"""Slope continuation bookkeeping on hand-made records (the solves themselves: test_periodic)."""

import math

from jaxwalk.continuation import last_stable, loss_of_stability


def _gait(slope, rho, converged=True, stability=None):
    text = stability or ("stable" if rho < 1 else "unstable: a complex pair outside the unit circle")
    return dict(slope_deg=slope, spectral_radius=rho, converged=converged, stability=text)


def test_loss_of_stability_interpolates_the_crossing_and_names_it():
    gaits = [_gait(-1.0, 0.4), _gait(-0.8, 0.7), _gait(-0.6, 0.9), _gait(-0.4, 1.1), _gait(-0.2, 1.5)]
    lo = loss_of_stability(gaits)
    assert math.isclose(lo["slope_deg"], -0.5) and lo["last_stable_deg"] == -0.6
    assert "complex pair" in lo["how"]
    assert math.isclose(lo["cot"], math.sin(math.radians(0.5)))


def test_loss_of_stability_edge_cases():
    assert loss_of_stability([_gait(-1.0, 0.5), _gait(-0.5, 0.6)])["how"] == "stable over the whole range"
    assert loss_of_stability([_gait(-1.0, 1.2)])["slope_deg"] is None
    # a failed solve ends the branch: the crossing is not extrapolated past it
    lo = loss_of_stability([_gait(-1.0, 0.5), _gait(-0.8, 0.6, converged=False), _gait(-0.6, 1.2)])
    assert lo["slope_deg"] is None and lo["last_stable_deg"] == -1.0 and "did not converge" in lo["how"]


def test_last_stable_walk_is_before_the_first_failure():
    walks = [
        dict(slope_deg=s, stable=ok) for s, ok in ((-1.0, True), (-0.8, True), (-0.6, False), (-0.4, True))
    ]
    assert last_stable(walks)["slope_deg"] == -0.8
    assert last_stable([dict(slope_deg=-1.0, stable=False)]) is None
