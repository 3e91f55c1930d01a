"""Bad input gets a clear error naming the value and its limit, never a number."""
import numpy as np
import pytest

from rotorbearing import JournalBearing
from rotorbearing.bearing import BearingInputError

OM = 100.0


@pytest.mark.parametrize("r, needle", [([170e-6, 0], "clearance"), ([0, -200e-6], "clearance"),
                                       ([121e-6, -121e-6], "clearance")])
def test_eccentricity_at_or_beyond_clearance(r, needle):
    with pytest.raises(BearingInputError, match=needle):
        JournalBearing().evaluate(r, [0, 0], OM)


def test_tilt_that_touches_at_the_bearing_edge():
    jb = JournalBearing(tilt_x=0.01, z_offset=0.015)  # e at the edge = 0.01 * 0.025 = 250 um > 170 um
    with pytest.raises(BearingInputError, match="film thickness <= 0"):
        jb.evaluate([0, 0], [0, 0], OM)


@pytest.mark.parametrize("kwargs", [dict(r=[np.nan, 0]), dict(v=[0, np.inf]), dict(a=[np.nan, 0]),
                                    dict(omega=np.nan), dict(r=[0, 0, 0])])
def test_non_finite_or_misshaped_inputs(kwargs):
    args = dict(r=[0, 0], v=[0, 0], omega=OM, a=[0, 0]) | kwargs
    with pytest.raises(BearingInputError) as info:
        JournalBearing().evaluate(**args)
    assert list(kwargs)[0] in str(info.value)


@pytest.mark.parametrize("name", ["viscosity", "clearance", "radius", "length", "density"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan])
def test_non_positive_parameters(name, value):
    with pytest.raises(BearingInputError, match=name):
        JournalBearing(**{name: value})


@pytest.mark.parametrize("mesh", [dict(n_circumferential=0), dict(n_axial=0), dict(n_axial=2.5)])
def test_meshes_with_fewer_than_one_element(mesh):
    with pytest.raises(BearingInputError, match=list(mesh)[0]):
        JournalBearing(**mesh)


def test_unknown_option_is_named():
    with pytest.raises(BearingInputError, match="viscosty"):
        JournalBearing(viscosty=0.02)


def test_clearance_not_smaller_than_radius():
    with pytest.raises(BearingInputError, match="smaller than radius"):
        JournalBearing(radius=1e-3, clearance=2e-3)


def test_negative_end_pressure():
    with pytest.raises(BearingInputError, match="p_end_1"):
        JournalBearing(p_end_1=-1.0)
