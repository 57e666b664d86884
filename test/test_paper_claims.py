"""Statements of the paper (sections 3-5) that the model must reproduce.

Positions: the four of the figures, x = 0 (front support), 3.25 (l/4), 4.875 (3l/8) and
6.5 m (mid-car), plus the nine default positions where a statement is about the whole car.
"""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.core.model import CarBodyModel, comfort_profile, stiff_support_transfer
from beam_comfort_ros.core.params import DEFAULT_POSITIONS_M, Settings

V300 = 300.0 / 3.6
FOUR = (0.0, 3.25, 4.875, 6.5)
PAPER = Settings().replace({"speed.fixed_mps": V300})
RIGID = PAPER.replace({"structure.rigid": True})


def profile(settings: Settings, positions=FOUR, **changes) -> np.ndarray:
    s = settings.replace({**changes, "comfort.positions_m": positions})
    return np.array(comfort_profile(s).comfort_index)


@pytest.fixture(scope="module")
def f3_sweep():
    f3 = np.round(np.arange(6.0, 20.0001, 0.1), 6)
    rows = np.array([profile(PAPER, DEFAULT_POSITIONS_M,
                             **{"structure.first_bending_frequency_hz": float(f)})
                     for f in f3])
    return f3, rows


def local_minima(x, y):
    i = np.flatnonzero((y[1:-1] < y[:-2]) & (y[1:-1] < y[2:])) + 1
    return x[i]


def test_fig5_bounce_frequency_extremes():
    soft = profile(RIGID, DEFAULT_POSITIONS_M, **{"suspension.bounce_frequency_hz": 0.5})
    hard = profile(RIGID, DEFAULT_POSITIONS_M, **{"suspension.bounce_frequency_hz": 2.0})
    # c_I < 0.5 at the figure's positions (front half); the rear support, which the
    # figure does not show, reads 0.505 (the delayed rear input makes the car asymmetric).
    assert np.all(soft[:5] < 0.5)
    assert np.all(soft < 0.52)
    assert hard[0] > 8.0 and hard[-1] > 8.0
    # geometric filtering: mid-car far better than the supports on the stiff suspension
    assert hard[4] < 0.3 * hard[0]


def test_fig6_damping_helps_with_diminishing_returns():
    xi = [0.01, 0.02, 0.05, 0.07, 0.1]
    rows = np.array([profile(RIGID, **{"suspension.damping_ratio": x}) for x in xi])
    assert np.all(np.diff(rows, axis=0) < 0)
    gain_first, gain_last = rows[0] - rows[1], rows[3] - rows[4]
    assert np.all(gain_last < 0.2 * gain_first)


def test_fig4_geometric_filtering():
    f = np.array([(n + 0.5) * V300 / 13.0 for n in range(20)])
    f = f[f < 30.0]
    assert f.size == 5
    h = stiff_support_transfer([0.0, 6.5, 13.0], f, V300, 13.0)
    np.testing.assert_allclose(np.abs(h[[0, 2]]), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.abs(h[1]), 0.0, atol=1e-12)
    # the model itself on stiff supports
    m = CarBodyModel(RIGID.car, RIGID.suspension, RIGID.structure, [0.0, 6.5, 13.0],
                     support_stiffness_n_m=1e14, support_damping_n_s_m=0.0)
    hm = np.abs(m.transfer_function(f, V300))
    np.testing.assert_allclose(hm[[0, 2]], 1.0, atol=1e-5)
    np.testing.assert_allclose(hm[1], 0.0, atol=1e-5)


def test_fig8_local_minimum_near_9p3_hz_at_every_position(f3_sweep):
    f3, rows = f3_sweep
    for j, x in enumerate(DEFAULT_POSITIONS_M):
        mins = local_minima(f3, rows[:, j])
        assert np.any((mins >= 9.0) & (mins <= 9.6)), (x, mins)
        # stiffening beyond it worsens comfort
        i93 = int(np.argmin(np.abs(f3 - mins[(mins >= 9.0) & (mins <= 9.6)][0])))
        assert rows[i93 + 10, j] > rows[i93, j]


@pytest.mark.parametrize("x", FOUR)
def test_fig8_worse_again_before_16_hz(f3_sweep, x):
    f3, rows = f3_sweep
    j = DEFAULT_POSITIONS_M.index(x)
    mins = local_minima(f3, rows[:, j])
    late = mins[(mins >= 15.0) & (mins < 16.0)]
    assert late.size == 1, (x, mins)
    i = int(np.argmin(np.abs(f3 - late[0])))
    assert rows[i + 1, j] > rows[i, j]  # rising again before 16 Hz


@pytest.mark.parametrize("x", FOUR)
def test_fig8_flexible_car_never_better_than_rigid(f3_sweep, x):
    f3, rows = f3_sweep
    j = DEFAULT_POSITIONS_M.index(x)
    rigid = profile(RIGID, [x])[0]
    assert np.all(rows[:, j] > rigid)


def test_fig9_rigid_asymptote():
    rigid = profile(RIGID)
    np.testing.assert_allclose(profile(PAPER, **{"structure.first_bending_frequency_hz":
                                                 40.0}), rigid, rtol=0.03)
    np.testing.assert_allclose(profile(PAPER, **{"structure.first_bending_frequency_hz":
                                                 1000.0}), rigid, rtol=1e-3)
    # and at 8 Hz the flexible car is far from it
    assert np.max(np.abs(profile(PAPER) / rigid - 1)) > 0.5


@pytest.mark.parametrize("eta", [0.02, 0.05, 0.1])
def test_fig3_viscous_more_optimistic_than_complex(eta):
    pos = (0.0, 6.5)
    complex_ = profile(PAPER, pos, **{"structure.loss_factor": eta})
    viscous = profile(PAPER, pos, **{"structure.loss_factor": eta,
                                     "structure.damping_model": "viscous"})
    assert np.all(viscous < complex_)


def test_fig11_12_loss_factor_helps_with_diminishing_returns():
    eta = [0.01, 0.1, 0.5, 0.9]
    rows = np.array([profile(PAPER, **{"structure.loss_factor": e}) for e in eta])
    assert np.all(np.diff(rows, axis=0) < 0)
    assert np.all(rows[2] - rows[3] < rows[0] - rows[1])


def test_fig13_15_speed_non_monotonic():
    kmh = np.arange(90.0, 500.0001, 5.0)
    m = CarBodyModel(PAPER.car, PAPER.suspension, PAPER.structure, FOUR)
    rows = np.array([m.comfort_index_ore(v / 3.6, 6e-7).comfort_index for v in kmh])
    for j in range(len(FOUR)):
        c = rows[:, j]
        inner = c[kmh <= 360]
        d = np.sign(np.diff(inner))
        assert np.any(d > 0) and np.any(d < 0)
        # Fig. 15: beyond today's speeds comfort starts improving again (a maximum there)
        high = (kmh > 360) & (kmh < 500)
        i_max = int(np.argmax(np.where(high, c, -np.inf)))
        assert c[i_max] > c[-1] and c[i_max] > c[np.flatnonzero(kmh == 360)[0]]
    # 300 -> 360 km/h worsens comfort at the supports, l/8... and mid-car
    i300, i360 = np.flatnonzero(kmh == 300)[0], np.flatnonzero(kmh == 360)[0]
    for j in (0, 2, 3):
        assert rows[i360, j] > 1.2 * rows[i300, j]
