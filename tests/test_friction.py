"""Road friction data: the presets' published ranges, the profile's validation and its
flat arrays against a direct reading of the patches, and the linear-tire refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bicycle_env.vehicle.friction import (
    MU_PRESETS,
    FrictionPatch,
    FrictionProfile,
    mu_preset,
    require_grip_limited_tire,
)

# Wong, Theory of Ground Vehicles, Table 1.3, peak values (a range or one value).
WONG_PEAK = {"dry_asphalt": (0.8, 0.9), "wet_asphalt": (0.5, 0.7), "snow": (0.2, 0.2), "ice": (0.1, 0.1)}


def test_presets_cover_the_published_values_in_order_of_grip():
    assert set(MU_PRESETS) == set(WONG_PEAK)
    for name, (low, high) in WONG_PEAK.items():
        p = mu_preset(name)
        assert p.low == low and p.high >= high and p.low <= p.nominal <= p.high
        assert "Wong" in p.source
    nominal = [mu_preset(n).nominal for n in ("dry_asphalt", "wet_asphalt", "snow", "ice")]
    assert nominal == sorted(nominal, reverse=True)
    with pytest.raises(ValueError, match="'gravel'"):
        mu_preset("gravel")


def _direct_mu(profile, s, vehicle_mu):
    for patch in profile.patches:
        if patch.start <= s < patch.end:
            return patch.mu
    return vehicle_mu if profile.base_mu is None else profile.base_mu


@st.composite
def profiles(draw):
    cuts = sorted(draw(st.lists(st.floats(0.0, 1000.0), min_size=0, max_size=12, unique=True)))
    patches = []
    for start, end in zip(cuts[::2], cuts[1::2]):
        if draw(st.booleans()):
            patches.append((start, end, draw(st.floats(0.05, 1.2))))
    draw(st.randoms()).shuffle(patches)
    base = draw(st.one_of(st.none(), st.floats(0.05, 1.2)))
    return FrictionProfile(tuple(patches), base)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(profiles(), st.lists(st.floats(-10.0, 1100.0), min_size=1, max_size=50))
def test_the_flat_arrays_read_as_the_patches(profile, s):
    edges, values = profile.as_arrays(0.9)
    assert np.all(np.diff(edges) > 0) and len(values) == len(edges) + 1
    probes = np.concatenate([np.array(s), edges, np.nextafter(edges, -np.inf)])
    got = profile.mu_at(probes, 0.9)
    assert np.array_equal(got, [_direct_mu(profile, x, 0.9) for x in probes])


def test_touching_patches_share_an_edge():
    profile = FrictionProfile(((10.0, 20.0, 0.3), (20.0, 30.0, 0.1)))
    edges, values = profile.as_arrays(1.0)
    assert edges.tolist() == [10.0, 20.0, 30.0] and values.tolist() == [1.0, 0.3, 0.1, 1.0]
    assert profile.patches[0] == FrictionPatch(10.0, 20.0, 0.3) and profile.min_mu == 0.1


def test_from_presets_uses_the_nominal_values():
    profile = FrictionProfile.from_presets([(50.0, 80.0, "ice")], base="wet_asphalt")
    assert profile.mu_at([0.0, 60.0], 1.0).tolist() == [0.6, 0.1]


@pytest.mark.parametrize("patches, base, match", [
    (((20.0, 10.0, 0.3),), None, "start < end"),
    (((-1.0, 10.0, 0.3),), None, "start < end"),
    (((0.0, math.nan, 0.3),), None, "end must be a finite"),
    (((0.0, 10.0, 0.0),), None, "patch 0 mu"),
    (((0.0, 10.0, math.inf),), None, "patch 0 mu"),
    (((0.0, 10.0, 0.3), (5.0, 20.0, 0.2)), None, "overlap"),
    (((0.0, 10.0),), None, r"\(start, end, mu\)"),
    ((), -0.5, "base_mu"),
])
def test_invalid_profiles_are_refused_naming_the_fault(patches, base, match):
    with pytest.raises(ValueError, match=match):
        FrictionProfile(patches, base)


def test_the_linear_tire_refuses_friction_variation():
    with pytest.raises(ValueError, match="linear tire.*no grip limit"):
        require_grip_limited_tire("linear", "a friction profile")
    with pytest.raises(ValueError, match="a mu range"):
        require_grip_limited_tire(0, "a mu range")
    require_grip_limited_tire("nonlinear", "a friction profile")
