"""Harmonics of a rotor orbit: signal tools free of any rotor or bearing model.

The orbit's complex form ``z = x + i y`` is written as
``z(t) = z_0 + sum_n (f_n e^{i n Omega t} + b_n e^{-i n Omega t})`` (forward / backward whirl at nX)
and fitted by linear least squares (exact for uniform sampling over whole revolutions). The 1X part
is the best-fit ellipse: semi-major axis ``|f_1| + |b_1|``, semi-minor ``| |f_1| - |b_1| |``, major
axis direction ``(arg f_1 + arg b_1) / 2``. A backward 3X part squares the ellipse (paper, Fig. 8b).

* :func:`orbit_harmonics`, :func:`orbit_metrics`: the decomposition and the ellipse metrics;
* :func:`resample_revolution`: the last whole revolution on a uniform key-phasor grid;
* :func:`orbit_deviation`: largest distance between two orbits over one revolution (same key-phasor
  time base), relative to the first orbit's semi-major axis.

An orbit is a ``(t, xy)`` pair or any result object with ``times`` (s), ``disk`` ((n, 2) m) and
``speed_rps`` (rev/s), such as :class:`rotorbearing.models.OrbitResult`. This is the bottom layer:
it imports nothing from the package (``docs/architecture.md``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["OrbitMetrics", "orbit_harmonics", "orbit_metrics", "orbit_deviation", "resample_revolution"]


def _as_orbit(orbit, xy=None):
    """(t, xy, omega) from an orbit result (``times``, ``disk``, ``speed_rps``) or a (t, xy) pair."""
    if hasattr(orbit, "times") and hasattr(orbit, "disk"):
        return np.asarray(orbit.times, float), np.asarray(orbit.disk, float), 2 * math.pi * orbit.speed_rps
    if xy is None:
        t, xy = orbit
    else:
        t = orbit
    return np.asarray(t, float), np.asarray(xy, float), None


def orbit_harmonics(times, xy, omega: float, orders=(1, 2, 3)) -> dict:
    """Least-squares harmonic decomposition of ``z = x + i y``.

    Returns ``{"mean": z_0, n: (f_n, b_n) for n in orders}`` (complex amplitudes; forward
    ``f_n e^{i n Omega t}``, backward ``b_n e^{-i n Omega t}``; t as given, so with the key-phasor
    time base phases refer to the unbalance along +x).
    """
    t = np.asarray(times, float)
    xy = np.asarray(xy, float)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] != t.size:
        raise ValueError(f"xy must have shape (len(times), 2), got {xy.shape} for {t.size} times")
    orders = [int(n) for n in orders]
    if len(orders) * 2 + 1 > t.size:
        raise ValueError(f"{t.size} samples are too few for harmonics {orders}")
    z = xy[:, 0] + 1j * xy[:, 1]
    cols = [np.ones_like(t, dtype=complex)]
    for n in orders:
        cols += [np.exp(1j * n * omega * t), np.exp(-1j * n * omega * t)]
    B = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(B, z, rcond=None)
    out = {"mean": complex(coef[0])}
    for i, n in enumerate(orders):
        out[n] = (complex(coef[1 + 2 * i]), complex(coef[2 + 2 * i]))
    return out


@dataclass
class OrbitMetrics:
    mean: np.ndarray  # (2,) orbit centre, m
    forward: dict  # n -> complex forward amplitude f_n, m
    backward: dict  # n -> complex backward amplitude b_n, m
    semi_major: float  # 1X ellipse, m
    semi_minor: float  # m
    major_axis_angle_rad: float  # direction of the major axis (mod pi)
    whirl: str  # "forward" or "backward" (1X)
    peak_radius: float  # max distance from the centre over the samples, m

    def amplitudes(self) -> dict:
        """{"f1": |f_1|, "b1": |b_1|, ...} in m."""
        out = {}
        for n in self.forward:
            out[f"f{n}"] = abs(self.forward[n])
            out[f"b{n}"] = abs(self.backward[n])
        return out


def orbit_metrics(times, xy=None, omega: float | None = None, orders=(1, 2, 3)) -> OrbitMetrics:
    """Shape metrics of an orbit: ``orbit_metrics(t, xy, omega)`` or ``orbit_metrics(orbit_result)``."""
    t, xy, w = _as_orbit(times, xy)
    omega = w if omega is None else omega
    if omega is None:
        raise ValueError("omega (rad/s) is required for a (t, xy) orbit")
    h = orbit_harmonics(t, xy, omega, orders if 1 in orders else (1, *orders))
    f1, b1 = h[1]
    z0 = h["mean"]
    return OrbitMetrics(
        mean=np.array([z0.real, z0.imag]),
        forward={n: h[n][0] for n in orders}, backward={n: h[n][1] for n in orders},
        semi_major=abs(f1) + abs(b1), semi_minor=abs(abs(f1) - abs(b1)),
        major_axis_angle_rad=float(np.angle(f1 * b1) / 2) if abs(f1 * b1) > 0 else float(np.angle(f1 + b1)),
        whirl="forward" if abs(f1) >= abs(b1) else "backward",
        peak_radius=float(np.max(np.abs((xy[:, 0] - z0.real) + 1j * (xy[:, 1] - z0.imag)))),
    )


def resample_revolution(times, xy, omega: float, n: int = 512) -> np.ndarray:
    """The orbit's last whole revolution at ``n`` uniform key-phasor phases (periodic linear interpolation)."""
    t = np.asarray(times, float)
    xy = np.asarray(xy, float)
    period = 2 * math.pi / omega
    keep = t >= t[-1] - period * (1 - 1e-9) - (t[1] - t[0] if t.size > 1 else 0)
    tk, xk = t[keep], xy[keep]
    phase = np.mod(tk, period)
    order = np.argsort(phase)
    phase, xk = phase[order], xk[order]
    grid = period * np.arange(n) / n
    return np.stack([np.interp(grid, phase, xk[:, i], period=period) for i in range(2)], axis=1)


def orbit_deviation(orbit_a, orbit_b, omega: float | None = None, *, remove_mean: bool = True, n: int = 512) -> float:
    """max over one revolution of |z_a(t) - z_b(t)| / semi-major axis of orbit a.

    Orbits are OrbitResults or (t, xy) pairs on the key-phasor time base; ``remove_mean`` compares
    the shapes about their own centres (the paper's Fig. 8b), otherwise absolute positions.
    """
    ta, xa, wa = _as_orbit(orbit_a)
    tb, xb, wb = _as_orbit(orbit_b)
    omega = omega or wa or wb
    if omega is None:
        raise ValueError("omega (rad/s) is required for (t, xy) orbits")
    ra = resample_revolution(ta, xa, omega, n)
    rb = resample_revolution(tb, xb, omega, n)
    if remove_mean:
        ra = ra - orbit_metrics(ta, xa, omega).mean
        rb = rb - orbit_metrics(tb, xb, omega).mean
    semi = orbit_metrics(ta, xa, omega).semi_major
    return float(np.max(np.hypot(*(ra - rb).T)) / semi)
