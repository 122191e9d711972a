"""The sea's models (world/waves.py, and the waves, wind and current disturbances) verified against
their own definitions: the simulated elevation's and gusts' spectra against the targets, Hs, the
Gauss–Markov current's time constant and variance, the forces' symmetries, the same seed the same sea."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.disturbance import stream
from fleet.disturbances import sea_of
from fleet.protocol import Truth, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import parse_scenario
from world import waves

DT = 0.2  # s: the control period a force is held over


def welch(x: np.ndarray, dt: float, segment: int) -> tuple[np.ndarray, np.ndarray]:
    """The one-sided power spectral density of ``x`` (units²/Hz) by Welch's method: Hann-windowed
    segments of ``segment`` samples, half overlapping."""
    window = np.hanning(segment)
    step = segment // 2
    starts = range(0, len(x) - segment + 1, step)
    spectra = [np.abs(np.fft.rfft((x[s:s + segment] - x[s:s + segment].mean()) * window)) ** 2 for s in starts]
    psd = np.mean(spectra, axis=0) * 2 * dt / np.sum(window ** 2)
    return np.fft.rfftfreq(segment, dt), psd


def chunked(fn, t: np.ndarray, size: int = 8192) -> np.ndarray:
    """fn over ``t`` a chunk at a time (a record × the components would not fit in memory at once)."""
    return np.concatenate([fn(t[i:i + size]) for i in range(0, len(t), size)])


def band_energy(f: np.ndarray, s: np.ndarray, lo: float, hi: float) -> float:
    inside = (f >= lo) & (f < hi)
    return float(np.sum(s[inside]) * (f[1] - f[0]))


@pytest.mark.slow  # long records: seconds each
@pytest.mark.parametrize("hs, tp, gamma", [(0.02, 1.0, 3.3), (0.05, 1.6, 1.0), (0.10, 2.5, 7.0)])
def test_the_elevations_spectrum_and_hs_are_the_asked_ones(hs, tp, gamma):
    sea = waves.Sea.draw(stream(7, "test"), hs, tp, gamma, 0.0, None, 200)
    dt, n = 0.05, 2 ** 17  # 6554 s of record
    t = np.arange(n) * dt
    zeta = chunked(lambda ts: np.cos(np.multiply.outer(ts, sea.w) + sea.phase) @ sea.a, t)  # at (0, 0)
    assert 4 * zeta.std() == pytest.approx(hs, rel=0.05)  # Hs from the record
    f, psd = welch(zeta, dt, 4096)
    wp = 2 * math.pi / tp
    for lo, hi in [(0.6, 0.85), (0.85, 1.0), (1.0, 1.2), (1.2, 1.6), (1.6, 2.5)]:  # × ωp
        w = np.linspace(lo * wp, hi * wp, 2001)
        target = float(np.trapezoid(waves.jonswap(w, hs, tp, gamma), w))  # m²
        simulated = band_energy(f, psd, lo * wp / (2 * math.pi), hi * wp / (2 * math.pi))
        assert simulated == pytest.approx(target, rel=0.10), (lo, hi)


def test_a_short_crested_sea_spreads_its_directions_about_the_mean():
    long, short = (waves.Sea.draw(stream(1, "s"), 0.05, 1.2, 3.3, math.radians(30), s, 400) for s in (None, 4.0))
    assert np.all(long.beta == math.radians(30))
    spread = np.degrees(short.beta - math.radians(30))
    # cos^(2s)(β/2) with s = 4: a standard deviation of about 2/√(2s + 1) rad ≈ 38°
    assert abs(np.mean(spread)) < 6 and 30 < np.std(spread) < 46


def test_the_wave_forces_have_the_symmetries_of_the_box():
    sea = waves.Sea.draw(stream(3, "f"), 0.05, 1.2, 3.3, 0.0, None, 50)
    head = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # heading east, the waves travel east: from astern
    beam = np.array([[0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0]])  # heading north: the waves from starboard
    for t in (0.0, 1.3, 7.7):
        f_head = sea.forces(t, head, 1.2, 0.3, 0.03, drift=False)[0]
        f_beam = sea.forces(t, beam, 1.2, 0.3, 0.03, drift=False)[0]
        assert abs(f_head[1]) < 1e-9 and abs(f_head[2]) < 1e-9 and abs(f_beam[0]) < 1e-9
    drift = np.mean([sea.forces(t, head, 1.2, 0.3, 0.03)[0] - sea.forces(t, head, 1.2, 0.3, 0.03, drift=False)[0]
                     for t in np.arange(0, 600, 0.5)], axis=0)
    mean = float(np.sum(0.5 * waves.RHO * waves.G * 0.3 * (1 - np.exp(-2 * sea.k * 0.03)) * sea.a ** 2))
    assert drift[0] == pytest.approx(mean, rel=0.05) and abs(drift[1]) < 1e-9  # along the waves, Σ T a²


@pytest.mark.slow
def test_the_gust_spectrum_is_the_harris_one():
    gusts = waves.Gusts.draw(stream(5, "g"), 2.0, 20.0, 0.0026, 200, 0.5 / DT)  # V/L = 0.1 Hz
    t = np.arange(2 ** 17) * DT
    u = chunked(gusts.speed, t)
    f, psd = welch(u, DT, 8192)
    for lo, hi in [(0.005, 0.02), (0.02, 0.05), (0.05, 0.1), (0.1, 0.3), (0.3, 1.0)]:
        fine = np.linspace(lo, hi, 4001)
        target = float(np.trapezoid(waves.harris(fine, 2.0, 20.0), fine))
        assert band_energy(f, psd, lo, hi) == pytest.approx(target, rel=0.10), (lo, hi)


def test_a_steady_wind_pushes_a_still_hull_downwind():
    still = np.zeros((2, 6))
    still[1, 2] = math.pi / 2  # the second heads north
    f = waves.wind_forces(still, 2.0, 0.0, 0.03, 0.12, 1.2, 0.7, 0.8, 0.1)  # blowing east
    q = 0.5 * waves.RHO_AIR * 4.0
    assert f[0] == pytest.approx([0.7 * q * 0.03, 0.0, 0.0], abs=1e-12)  # from astern: pushed ahead
    assert f[1] == pytest.approx([0.0, -0.8 * q * 0.12, 0.0], abs=1e-12)  # from port: pushed to starboard


@pytest.mark.slow
def test_the_gauss_markov_current_has_the_asked_variance_and_time_constant():
    rng, sigma, tau = stream(9, "c"), 0.05, 20.0
    x = np.empty((200_000, 2))
    x[0] = sigma * rng.standard_normal(2)
    for n in range(1, len(x)):
        x[n] = waves.gauss_markov_step(x[n - 1], sigma, tau, DT, rng)
    assert x.std(axis=0) == pytest.approx([sigma, sigma], rel=0.05)
    lag = round(tau / DT)
    rho = [np.corrcoef(x[:-lag, k], x[lag:, k])[0, 1] for k in (0, 1)]
    assert rho == pytest.approx([math.exp(-1)] * 2, abs=0.05)


SEA = """name = "sea"
brain = "pid"
seed = {seed}
[sim]
t_max = 6.0
[task]
kind = "station_keeping"
pose = [0.0, 0.0, 0.0]
hold = 100.0
[[vessel]]
id = "A"
pose = [0.0, 0.0, 0.0]
[[disturbance]]
kind = "waves"
hs = 0.03
tp = 1.2
spreading = 5.0
[[disturbance]]
kind = "wind"
speed = 1.5
direction = 45.0
length_scale = 36.0
[[disturbance]]
kind = "current"
value = [0.02, 0.0]
sigma = 0.01
tau = 30.0
"""


def taus(seed: int) -> list[list[float]]:
    sink = MemorySink()
    run_inprocess(parse_scenario(SEA.format(seed=seed)), sink=sink)
    return [decode(p, Truth).tau_d for k, p, _ in sink.messages if k.endswith("/truth")]


def test_the_same_seed_gives_the_same_sea_and_another_seed_another():
    first = taus(1)
    assert first == taus(1) and first != taus(2) and len(first) == 30
    assert max(abs(f[0]) for f in first) > 0.01  # a sea that pushes


@pytest.mark.parametrize("table, message", [
    ('kind = "waves"\nhs = -0.1\ntp = 1.0', "disturbance[0].hs: Input should be greater than or equal to 0"),
    ('kind = "waves"\nhs = 0.1\ntp = 0.0', "disturbance[0].tp: Input should be greater than 0"),
    ('kind = "waves"\nhs = 0.1\ntp = 1.0\ngamma = 0.5', "disturbance[0].gamma: Input should be greater than or equal to 1"),
    ('kind = "waves"\nhs = 0.1\ntp = 1.0\nspreading = 0.5', "disturbance[0].spreading: Input should be greater than or equal to 1"),
    ('kind = "wind"\nspeed = -1.0', "disturbance[0].speed: Input should be greater than or equal to 0"),
    ('kind = "current"\nvalue = [0.1, 0.0]\ntau = 0.0', "disturbance[0].tau: Input should be greater than 0"),
])
def test_a_bad_sea_state_is_one_line_naming_the_field(table, message):
    from fleet.disturbance import DisturbanceError

    with pytest.raises(DisturbanceError) as err:
        sea_of(parse_scenario('name = "s"\n[task]\nkind = "station_keeping"\npose = [0.0, 0.0, 0.0]\n'
                              '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n[[disturbance]]\n' + table + "\n"))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_disturbance_tutorials_sea_state_is_a_valid_sea():
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "disturbance.md").read_text()
    block = page.split("A sea state is a few")[1].split("```toml\n")[1].split("```")[0]
    sc = parse_scenario(SEA.split("[[disturbance]]")[0].format(seed=1) + block)
    assert [(d.kind, type(x).__name__) for d, x in sea_of(sc).build(sc)] == [
        ("waves", "Waves"), ("wind", "Wind"), ("current", "Current")]
