"""Synthetic car-body accelerometers: per-input transfer functions, stationarity, bag."""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.body_comfort import measured_comfort_index
from beam_comfort_ros.core.car_body_synth import (
    body_acceleration,
    preroll_seconds,
    synthesize_with_car_body,
)
from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.model import CarBodyModel
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.synth import G_MPS2, synthesize
from beam_comfort_ros.core.welch import welch_segments

CAR = {"structure.first_bending_frequency_hz": 9.5, "structure.loss_factor": 0.02,
       "suspension.bounce_frequency_hz": 1.1, "suspension.damping_ratio": 0.08}


def _model(settings: Settings, positions) -> CarBodyModel:
    return CarBodyModel(settings.car, settings.suspension, settings.structure, positions, 30.0)


def test_support_transfer_functions_make_h2_with_the_delay() -> None:
    s = Settings()
    m = _model(s, [0.0, 3.0, 6.5, 13.0])
    f = np.linspace(0.1, 30, 301)
    g0, gl = m.support_transfer_functions(f)
    for v in (30.0, 83.333):
        np.testing.assert_allclose(g0 + np.exp(-2j * np.pi * f * 13.0 / v) * gl,
                                   m.transfer_function(f, v), rtol=1e-12, atol=1e-15)
    # symmetry of the car: the rear input seen from x is the front input seen from l - x
    np.testing.assert_allclose(gl[0], g0[3], rtol=1e-10)
    np.testing.assert_allclose(gl[2], g0[2], rtol=1e-10)


def test_two_independent_sine_inputs_give_the_steady_state_of_each_transfer_function() -> None:
    """Superposition with unrelated inputs (what a changing speed makes of z1 and z2)."""
    s = Settings().replace(CAR)
    m = _model(s, [2.0, 6.5])
    fs, n = 500.0, 60_000
    t = np.arange(n) / fs
    f1, f2 = 1.3, 7.7
    z1, z2 = 0.004 * np.sin(2 * np.pi * f1 * t), 0.001 * np.cos(2 * np.pi * f2 * t + 0.3)
    acc = body_acceleration(m, z1, z2, fs, pad_samples=n)
    g01, _ = m.support_transfer_functions([f1])
    _, gl2 = m.support_transfer_functions([f2])
    expected = (-(2 * np.pi * f1) ** 2 * np.real(g01[:, :1] * 0.004 * -1j
                                                  * np.exp(2j * np.pi * f1 * t))
                - (2 * np.pi * f2) ** 2 * np.real(gl2[:, :1] * 0.001
                                                  * np.exp(1j * (2 * np.pi * f2 * t + 0.3))))
    steady = slice(30_000, 50_000)  # after the start-up transient, before the end's
    err = np.max(np.abs(acc[:, steady] - expected[:, steady]))
    assert err < 2e-3 * np.max(np.abs(expected))


def test_recording_with_car_body_channels() -> None:
    s = Settings().replace(CAR)
    rec, body = synthesize_with_car_body(s, [0.0, 6.5], seconds=120, rate_hz=400,
                                         noise_mps2=0.01, seed=4, dropouts=[(50.0, 1.0)])
    assert body.preroll_s == preroll_seconds(_model(s, [0.0, 6.5]))
    np.testing.assert_array_equal(body.stamps_ns, rec.imu_stamps_ns)
    assert rec.imu_stamps_ns[0] == 1_700_000_000 * 10 ** 9
    assert rec.imu_stamps_ns.size == 120 * 400 - 400
    assert rec.speed_stamps_ns[0] == rec.imu_stamps_ns[0] and rec.speed_mps.size == 1200
    assert body.accel_mps2.shape == (2, rec.imu_stamps_ns.size)
    np.testing.assert_allclose(body.accel_mps2.mean(axis=1), G_MPS2, atol=0.01)
    noise = body.accel_mps2 - G_MPS2 - body.clean_mps2
    np.testing.assert_allclose(noise.std(axis=1), 0.01, rtol=0.02)
    # the journal boxes are those of synthesize() with the same arguments, run-in cut away
    ref = synthesize(seconds=120 + 2 * body.preroll_s, rate_hz=400, noise_mps2=0.01, seed=4,
                     car_length_m=13.0, start_stamp_s=1.7e9 - body.preroll_s)
    first = int(body.preroll_s * 400)
    kept = np.ones(120 * 400, dtype=bool)
    kept[50 * 400:51 * 400] = False
    np.testing.assert_array_equal(rec.front_mps2, ref.front_mps2[first:first + 48000][kept])
    # stationary from the first sample: the first and last 40 s give the same c_I as the
    # model's prediction (within the scatter of a 40 s Welch estimate)
    pred = _model(s, [0.0, 6.5]).comfort_index_ore(83.333, 6e-7).comfort_index
    for i in range(2):
        for part in (slice(0, 16000), slice(-16000, None)):
            f, p = welch_segments(body.clean_mps2[i, part], 400.0, 1600, 800)
            ci = measured_comfort_index(f, p.mean(axis=0), 30.0)
            assert ci == pytest.approx(pred[i], rel=0.12)


def test_changing_speed_runs_and_rejects_a_second_car_length() -> None:
    s = Settings()
    rec, body = synthesize_with_car_body(s, [6.5], seconds=30, rate_hz=300, seed=1,
                                         speed_profile=([0, 30], [40, 80]))
    assert rec.speed_mps[0] == pytest.approx(40.0) and rec.speed_mps[-1] > 75.0
    assert np.all(np.isfinite(body.accel_mps2))
    with pytest.raises(ParameterError, match="car_length_m=20.0.*car.length_m=13"):
        synthesize_with_car_body(s, [6.5], seconds=10, car_length_m=20.0)


def test_cli_writes_car_body_topics(tmp_path, capsys) -> None:
    from beam_comfort_ros.bag.cdr import decode_imu_batch
    from beam_comfort_ros.bag.reader import BagReader

    out = tmp_path / "run"
    assert main(["synth", str(out), "--seconds", "12", "--rate-hz", "250",
                 "--body-positions", "0,6.5", "--body-noise", "0",
                 "--set", "structure.first_bending_frequency_hz=9.5"]) == 0
    reader = BagReader(out)
    topics = {}
    for m in reader.messages():
        topics.setdefault(m.topic, []).append(m.data)
    assert {"/car_body/imu_0", "/car_body/imu_1"} <= set(topics)
    assert len(topics["/car_body/imu_1"]) == len(topics["/journal_box/front/imu"]) == 3000
    imu = decode_imu_batch(topics["/car_body/imu_1"])
    assert np.mean(imu.accel_mps2[:, 2]) == pytest.approx(G_MPS2, abs=0.01)
    assert "car-body channels at x = 0, 6.5 m" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "x"), "--seconds", "5", "--body-positions", "1",
                 "--set", "track.a_v_m_rad=1e-6"]) == 2
    assert "synth takes only car parameters" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "y"), "--seconds", "5",
                 "--set", "structure.loss_factor=0.02"]) == 2
    assert "need --body-positions" in capsys.readouterr().err
