"""The bearing model against published tables and the short-bearing closed form."""
import numpy as np
import pytest
from conftest import read_reference_csv
from short_bearing_reference import short_bearing_reference

from rotorbearing import JournalBearing

# Thin-film geometry for the classical tables (they assume c/R -> 0): R = 1, c = 1e-5 R.
R, C, MU, OMEGA = 1.0, 1e-5, 1.0, 2 * np.pi


def sommerfeld_and_attitude(bearing, eps, length):
    """R&B's S = (mu N / P)(R/c)^2 (N in rev/s, P = W/(L D)) and the attitude angle (deg)."""
    force = bearing.evaluate([eps * C, 0.0], [0.0, 0.0], OMEGA, linearize=False).force
    load = np.hypot(*force)
    S = MU * (OMEGA / (2 * np.pi)) / (load / (length * 2 * R)) * (R / C) ** 2
    attitude = np.degrees(np.arccos(-force[0] / load))  # angle between e (+x) and the load -F
    return S, attitude


RB_QUARTER = [row for row in read_reference_csv("raimondi_boyd_1958.csv")
              if row["L_over_D"] == "0.25" and row["eps"] <= 0.9]


@pytest.mark.parametrize("row", RB_QUARTER, ids=lambda r: f"eps={r['eps']}")
def test_raimondi_boyd_quarter_refined_mesh(row):
    """L/D = 1/4 within 2 % in S and 1 degree in attitude on a 64 x 12 mesh.

    R&B start the film at the line of thickest film (p = 0 there); we match that
    by prescribing p = 0 on the node line at phi = pi (eccentricity along +x).
    """
    length = 0.25 * 2 * R
    jb = JournalBearing(radius=R, clearance=C, length=length, viscosity=MU, density=1.0,
                        n_circumferential=64, n_axial=12, film_start_angle=np.pi)
    S, attitude = sommerfeld_and_attitude(jb, row["eps"], length)
    assert S == pytest.approx(row["S"], rel=0.02)
    assert attitude == pytest.approx(row["phi_deg"], abs=1.0)


def test_raimondi_boyd_free_lcp_needs_no_film_start_line():
    """Without the imposed line the LCP finds its own film start; still within 2 % and 1 degree."""
    length = 0.5
    jb = JournalBearing(radius=R, clearance=C, length=length, viscosity=MU, density=1.0,
                        n_circumferential=64, n_axial=12)
    for row in RB_QUARTER:
        S, attitude = sommerfeld_and_attitude(jb, row["eps"], length)
        assert S == pytest.approx(row["S"], rel=0.02)
        assert attitude == pytest.approx(row["phi_deg"], abs=1.0)


@pytest.mark.parametrize("kernel", ["numpy", "compiled"])
def test_raimondi_boyd_default_mesh_error_is_reported(kernel):
    """The paper's 16 x 3 mesh: the error stays within 2.5 % and 1.5 degrees (docs/mesh_convergence.md)."""
    length = 0.5
    jb = JournalBearing(radius=R, clearance=C, length=length, viscosity=MU, density=1.0, kernel=kernel)
    errors = []
    for row in RB_QUARTER:
        S, attitude = sommerfeld_and_attitude(jb, row["eps"], length)
        errors.append((S / row["S"] - 1, attitude - row["phi_deg"]))
    errors = np.array(errors)
    assert np.abs(errors[:, 0]).max() < 0.025
    assert np.abs(errors[:, 1]).max() < 1.5


@pytest.mark.parametrize("eps", [0.2, 0.5, 0.8])
def test_short_bearing_limit(eps):
    """L/D = 0.05: load, attitude and all eight K, D coefficients approach Ocvirk's closed form."""
    length = 0.05 * 2 * R
    ref = short_bearing_reference(eps, -np.pi / 2, R, C, length, MU, OMEGA)
    jb = JournalBearing(radius=R, clearance=C, length=length, viscosity=MU, density=1.0,
                        n_circumferential=256, n_axial=4)
    res = jb.evaluate(ref["e"], [0.0, 0.0], OMEGA)
    load = np.hypot(*ref["F"])
    assert np.linalg.norm(res.force - ref["F"]) / load < 0.015  # load and attitude together
    assert np.abs(res.stiffness - ref["K"]).max() / np.abs(ref["K"]).max() < 0.02
    assert np.abs(res.damping - ref["D"]).max() / np.abs(ref["D"]).max() < 0.02


def test_short_bearing_limit_is_approached_as_length_shrinks():
    """The deviation from Ocvirk shrinks as L/D -> 0 (it is a limit, not a coincidence)."""
    deviations = []
    for l_over_d in (0.2, 0.1, 0.05):
        length = l_over_d * 2 * R
        ref = short_bearing_reference(0.5, -np.pi / 2, R, C, length, MU, OMEGA)
        jb = JournalBearing(radius=R, clearance=C, length=length, viscosity=MU, density=1.0,
                            n_circumferential=256, n_axial=4)
        res = jb.evaluate(ref["e"], [0.0, 0.0], OMEGA, linearize=False)
        deviations.append(np.linalg.norm(res.force - ref["F"]) / np.hypot(*ref["F"]))
    assert deviations[0] > deviations[1] > deviations[2]
