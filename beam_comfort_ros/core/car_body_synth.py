"""Synthetic car-body accelerometers on top of a synthetic journal-box recording.

The body is the model of :mod:`.model` (beam on two spring-damper supports). Its two inputs
are the rail under the front support, ``z1(t) = z(s(t) + l)``, and under the rear one,
``z2(t) = z(s(t))`` (``s`` the rear axle's distance run): the rear input is the front one
``l / v`` later whatever the speed does. The model is linear and time-invariant in ``t``, so
the body displacement at ``x`` is ``G0(x) * z1 + Gl(x) * z2`` with ``G0``, ``Gl`` the
per-input transfer functions of :meth:`.model.CarBodyModel.support_transfer_functions`; it
holds under changing speed, where the single transfer function ``H2(x, f, v)`` does not.

The filtering is done in the frequency domain on the sampled inputs (zero-padded, so the
convolution is linear), and the acceleration is the exact spectral second derivative. The
recording is generated with a run-in before its first stamp and a run-out after its last
(each ten times the slowest modal decay time, at least 10 s) that are cut away, so the body
is in its stationary state throughout (the complex-modulus model is not causal: its response
also reaches back from later inputs, hence the run-out).
Each car-body channel is the vertical specific force ``d^2 w / dt^2 + g`` plus white
Gaussian noise from its own random stream (the journal-box channels are those of
:func:`.synth.synthesize` with the same arguments and pre-roll).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError
from .model import CarBodyModel
from .params import Settings
from .synth import DEFAULT_START_STAMP_S, G_MPS2, SynthRecording, synthesize

#: shortest pre-roll, s
MIN_PREROLL_S = 10.0
#: pre-roll in units of the slowest modal decay time
PREROLL_DECAY_TIMES = 10.0
#: longest pre-roll, s
MAX_PREROLL_S = 600.0
#: seed offset of the car-body noise stream (independent of the journal-box noise)
_NOISE_STREAM = 12


@dataclass(frozen=True, eq=False)
class CarBodyChannels:
    """Synthetic car-body accelerometers, sampled with the journal boxes.

    Attributes
    ----------
    positions_m : tuple of float
        Accelerometer positions from the front support, m.
    stamps_ns : ndarray of int64
        Sample stamps (those of the journal boxes), ns.
    accel_mps2 : ndarray, shape (n_positions, n_samples)
        Measured vertical specific force (gravity and noise included), m/s^2.
    clean_mps2 : ndarray, shape (n_positions, n_samples)
        The body's vertical acceleration without gravity and noise, m/s^2.
    noise_mps2 : float
        Standard deviation of the added white noise, m/s^2.
    settings : Settings
        The car the channels were computed with.
    preroll_s : float
        Length of the discarded run-in (and of the run-out), s.
    """

    positions_m: tuple[float, ...]
    stamps_ns: NDArray[np.int64]
    accel_mps2: NDArray[np.float64]
    clean_mps2: NDArray[np.float64]
    noise_mps2: float
    settings: Settings
    preroll_s: float


def body_acceleration(model: CarBodyModel, front_z_m: ArrayLike, rear_z_m: ArrayLike,
                      rate_hz: float, pad_samples: int = 0) -> NDArray[np.float64]:
    """Body acceleration at the model's positions for sampled support inputs.

    Parameters
    ----------
    model : CarBodyModel
        The car; its ``positions_m`` are where the acceleration is computed.
    front_z_m, rear_z_m : array_like, 1-D, same length
        Track displacement under the front and the rear support at uniform sample times, m.
    rate_hz : float
        Sample rate, Hz.
    pad_samples : int
        Zeros appended before the transform (at least the impulse response's length makes
        the convolution linear rather than circular).

    Returns
    -------
    ndarray, shape (n_positions, n_samples)
        ``d^2/dt^2 (G0 * z1 + Gl * z2)``, m/s^2 (inputs taken as zero before the first
        sample: start them early enough for the transient to die out).
    """
    z1 = np.asarray(front_z_m, dtype=float)
    z2 = np.asarray(rear_z_m, dtype=float)
    if z1.ndim != 1 or z1.shape != z2.shape or z1.size < 2:
        raise ParameterError("front_z_m", z1.shape, "needs two 1-D arrays of equal length >= 2")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ParameterError("rate_hz", rate_hz, "must be > 0 Hz")
    if pad_samples < 0:
        raise ParameterError("pad_samples", pad_samples, "must be >= 0")
    n = z1.size
    nfft = 1 << int(math.ceil(math.log2(n + pad_samples)))
    freq = np.fft.rfftfreq(nfft, 1.0 / rate_hz)
    g0, gl = model.support_transfer_functions(freq)
    d2 = -(2.0 * np.pi * freq) ** 2
    spec = (g0 * np.fft.rfft(z1, nfft)[None, :] + gl * np.fft.rfft(z2, nfft)[None, :]) * d2
    if nfft % 2 == 0:
        spec[:, -1] = 0.0  # Nyquist bin: no defined derivative
    return np.fft.irfft(spec, nfft, axis=1)[:, :n]


def preroll_seconds(model: CarBodyModel) -> float:
    """Pre-roll that lets the slowest mode settle: 10 decay times, within [10, 600] s.

    Modes above the comfort band (``model.f_max_hz``) are left out: with the complex modulus
    their computed widths are those of the non-causal hysteretic model, not decay rates that
    matter to the car-body channels.
    """
    slowest = max((1.0 / (2.0 * math.pi * max(r.half_width_hz, 1e-6))
                   for r in model.resonances if r.freq_hz <= model.f_max_hz), default=0.0)
    return float(min(MAX_PREROLL_S,
                     math.ceil(max(MIN_PREROLL_S, PREROLL_DECAY_TIMES * slowest))))


def synthesize_with_car_body(settings: Settings, body_positions_m: Sequence[float], *,
                             body_noise_mps2: float | None = None,
                             preroll_s: float | None = None, **synth_kwargs: Any
                             ) -> tuple[SynthRecording, CarBodyChannels]:
    """A synthetic recording with car-body accelerometers.

    Parameters
    ----------
    settings : Settings
        The car (``car.*``, ``suspension.*``, ``structure.*``; ``car.length_m`` is also the
        distance between the journal boxes). Other groups are not used.
    body_positions_m : sequence of float
        Accelerometer positions from the front support, m (within [0, l]).
    body_noise_mps2 : float or None
        White noise of the car-body channels, m/s^2 rms (default: the journal boxes').
    preroll_s : float or None
        Discarded run-in before the first stamp and run-out after the last, s (default
        :func:`preroll_seconds`; rounded up to whole seconds).
    **synth_kwargs
        Arguments of :func:`.synth.synthesize` (``seconds``, ``rate_hz``, ``speed_mps``,
        ``speed_profile``, ``noise_mps2``, ``seed``, ``dropouts``, ...); ``car_length_m``
        must be absent or equal ``settings.car.length_m``.

    Returns
    -------
    (SynthRecording, CarBodyChannels)
        The journal boxes and speed (pre-roll removed, dropouts applied to every IMU
        channel), and the car-body channels on the same stamps.
    """
    if not isinstance(settings, Settings):
        raise ParameterError("settings", settings, "must be a Settings")
    length = settings.car.length_m
    given = synth_kwargs.pop("car_length_m", None)
    if given is not None and not math.isclose(float(given), length, rel_tol=1e-12):
        raise ParameterError("car_length_m", given,
                             f"differs from car.length_m={length:g} m of the car")
    positions = tuple(float(x) for x in body_positions_m)
    model = CarBodyModel(settings.car, settings.suspension, settings.structure,
                         positions, settings.comfort.f_max_hz)
    pre = preroll_seconds(model) if preroll_s is None else float(preroll_s)
    if not (math.isfinite(pre) and pre >= 0):
        raise ParameterError("preroll_s", preroll_s, "must be >= 0 s")
    pre = float(math.ceil(pre))
    seconds = float(synth_kwargs.pop("seconds", 90.0))
    start = float(synth_kwargs.pop("start_stamp_s", DEFAULT_START_STAMP_S))
    dropouts = tuple(synth_kwargs.pop("dropouts", ()))
    profile = synth_kwargs.pop("speed_profile", None)
    if profile is not None:
        profile = (np.asarray(profile[0], dtype=float) + pre, profile[1])
    noise = float(synth_kwargs.get("noise_mps2", 0.02))
    body_noise = noise if body_noise_mps2 is None else float(body_noise_mps2)
    if not (math.isfinite(body_noise) and body_noise >= 0):
        raise ParameterError("body_noise_mps2", body_noise_mps2, "must be >= 0 m/s^2")
    seed = int(synth_kwargs.get("seed", 0))
    full = synthesize(seconds=seconds + 2.0 * pre, start_stamp_s=start - pre,
                      car_length_m=length, speed_profile=profile, **synth_kwargs)
    rate = full.rate_hz
    clean = body_acceleration(model, full.front_z_m, full.rear_z_m, rate,
                              pad_samples=int(math.ceil(pre * rate)))
    start_ns = int(round(start * 1e9))
    t_rel = (full.imu_stamps_ns - start_ns) / 1e9
    n_keep = int(round(seconds * rate))
    first = int(np.searchsorted(t_rel, -0.5 / rate))
    keep = np.zeros(t_rel.size, dtype=bool)
    keep[first:first + n_keep] = True
    for d_start, duration in dropouts:
        if not (math.isfinite(d_start) and math.isfinite(duration) and duration > 0):
            raise ParameterError("dropout", f"{d_start}:{duration}", "needs START:DURATION > 0")
        keep &= ~((t_rel >= d_start) & (t_rel < d_start + duration))
    speed_rate = float(synth_kwargs.get("speed_rate_hz", 10.0))
    n_speed = max(1, int(math.floor(seconds * speed_rate)))
    first_speed = int(np.searchsorted(full.speed_stamps_ns, start_ns))
    speed_keep = np.zeros(full.speed_stamps_ns.size, dtype=bool)
    speed_keep[first_speed:first_speed + n_speed] = True
    rec = _select(full, keep, speed_keep)
    rng = np.random.default_rng([seed, _NOISE_STREAM])
    clean = clean[:, keep]
    accel = clean + G_MPS2
    if body_noise > 0:
        accel = accel + rng.standard_normal(accel.shape) * body_noise
    body = CarBodyChannels(positions_m=positions, stamps_ns=rec.imu_stamps_ns.copy(),
                           accel_mps2=accel, clean_mps2=clean, noise_mps2=body_noise,
                           settings=settings, preroll_s=pre)
    return rec, body


def _select(rec: SynthRecording, imu_keep: NDArray[np.bool_],
            speed_keep: NDArray[np.bool_]) -> SynthRecording:
    """``rec`` with its IMU arrays cut by ``imu_keep`` and its speed arrays by
    ``speed_keep`` (fields named ``speed_*`` are speed arrays, the others IMU arrays)."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(rec):
        value = getattr(rec, f.name)
        if not isinstance(value, np.ndarray):
            continue
        mask = speed_keep if f.name.startswith("speed_") else imu_keep
        if value.shape[:1] != mask.shape:
            raise ParameterError(f.name, value.shape,
                                 "is neither an IMU nor a speed array of the recording")
        changes[f.name] = value[mask]
    return dataclasses.replace(rec, **changes)
