"""``keep_clear_of``: a keep-out ring around hazard cells, with the start's way out."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.core.errors import InvalidInput
from flightstack.core.types import GridSpec
from flightstack.planning import keep_clear_of

SPEC = GridSpec(0.0, 0.0, 0.1, 20, 20)


def test_cells_within_the_clearance_of_a_hazard_are_removed() -> None:
    trav = np.ones(SPEC.shape, dtype=bool)
    hazard = np.zeros(SPEC.shape, dtype=bool)
    hazard[:, 15:] = True  # unknown space on the right
    out = keep_clear_of(trav, hazard, SPEC, 0.3)
    # 0.3 m = 3 cells: columns 12-14 are too close, column 11 is clear.
    assert not out[:, 12:].any()
    assert out[:, :12].all()
    assert trav.all()  # the input is not modified


def test_zero_clearance_or_no_hazard_returns_the_mask_unchanged() -> None:
    trav = np.zeros(SPEC.shape, dtype=bool)
    trav[5:10, 5:10] = True
    hazard = np.zeros(SPEC.shape, dtype=bool)
    hazard[0, 0] = True
    assert np.array_equal(keep_clear_of(trav, hazard, SPEC, 0.0), trav)
    assert np.array_equal(keep_clear_of(trav, np.zeros_like(hazard), SPEC, 0.5), trav)


def test_a_start_inside_the_ring_keeps_an_escape_route_away_from_the_hazard() -> None:
    trav = np.ones(SPEC.shape, dtype=bool)
    hazard = np.zeros(SPEC.shape, dtype=bool)
    hazard[:, 15:] = True
    out = keep_clear_of(trav, hazard, SPEC, 0.3, start_cell=(10, 14))
    assert out[10, 14]
    # The way out runs left, towards more clearance, and joins the clear region.
    assert out[10, 11:14].all()
    assert not out[0, 14]  # the rest of the ring stays closed


def test_bad_input_is_refused() -> None:
    trav = np.ones(SPEC.shape, dtype=bool)
    with pytest.raises(InvalidInput, match="clearance"):
        keep_clear_of(trav, trav, SPEC, -1.0)
    with pytest.raises(InvalidInput, match="fit"):
        keep_clear_of(trav[:5], trav, SPEC, 0.2)


def test_grow_equals_a_disc_dilation() -> None:
    from scipy import ndimage

    from flightstack.planning import grow

    rng = np.random.default_rng(3)
    r = 5
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = yy**2 + xx**2 <= r * r
    for _ in range(5):
        mask = rng.random((60, 60)) < 0.02
        mask[20:30, 20:30] = True  # a solid block: interior cells stamp nothing extra
        assert np.array_equal(grow(mask, float(r)), ndimage.binary_dilation(mask, structure=disc))
    with pytest.raises(InvalidInput):
        grow(mask, -1.0)
