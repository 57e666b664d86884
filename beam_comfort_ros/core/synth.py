"""Synthetic journal-box recordings of a known track.

Track
    A realisation ``z(s)`` of the ORE B176 spectrum by spectral synthesis on a fine periodic
    grid: independent Gaussian cosine and sine amplitudes of variance ``S(Omega_k) dOmega``
    per spatial frequency ``Omega_k = 2 pi k / L`` (so the one-sided PSD of ``z`` is ``S``),
    plus an optional periodic feature ``A sin(2 pi s / lambda + phi)``. ``z'`` and ``z''`` come
    from the same sum (exact spectral derivatives). The spectrum is cut at
    ``Omega_max = 2 pi (0.4 rate) / v_max``: an ideal anti-alias filter at 40 % of the sample
    rate at the top speed (without it, the flat high-frequency journal-box spectrum would
    fold into the band). The grid spacing is ``pi / (16 Omega_max)`` (32 points per shortest
    wavelength), so linear interpolation of ``z'`` and ``z''`` errs by < 0.5 % at
    ``Omega_max`` and far less in the fit band.

Run
    The rear axle is at ``s(t)``, the front one at ``s(t) + l``, so the rear sees the front's
    rail ``l / v`` later. ``s(t)`` integrates the speed (constant, or a piecewise-linear
    profile), ``a(t) = dv/dt``. The journal-box specific force is
    ``d^2 z/dt^2 + g = z''(s) v^2 + z'(s) a + 9.80665`` m/s^2 plus white Gaussian noise.

Writing the result as a bag is :func:`beam_comfort_ros.cli.synth.write_bag`'s business; this
module only makes arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import stamps
from .errors import DataError, ParameterError
from .geo import destination
from .params import PARAMETERS
from .track_spectrum import OMEGA_C_RAD_M, OMEGA_R_RAD_M, ORE_MID_A_V_M_RAD, ore_psd

#: the speed and the car of a recording when not given: the settings' defaults
DEFAULT_SPEED_MPS = float(PARAMETERS["speed.fixed_mps"].default)  # type: ignore[arg-type]
DEFAULT_CAR_LENGTH_M = float(PARAMETERS["car.length_m"].default)  # type: ignore[arg-type]

SpatialPsd = Callable[[NDArray[np.float64]], NDArray[np.float64]]

G_MPS2 = 9.80665
#: default first stamp of synthetic recordings (2023-11-14T22:13:20Z), s
DEFAULT_START_STAMP_S = 1_700_000_000.0


@dataclass(frozen=True, eq=False)
class TrackRealisation:
    """``z``, ``z'``, ``z''`` of a track on a uniform periodic grid starting at 0 m."""

    dx_m: float
    z_m: NDArray[np.float64]
    dz: NDArray[np.float64]
    d2z_per_m: NDArray[np.float64]

    @property
    def length_m(self) -> float:
        return self.dx_m * self.z_m.size

    def sample(self, s_m: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                         NDArray[np.float64],
                                                         NDArray[np.float64]]:
        """``(z(s), z'(s), z''(s))`` by linear interpolation."""
        grid = np.arange(self.z_m.size) * self.dx_m
        return (np.interp(s_m, grid, self.z_m), np.interp(s_m, grid, self.dz),
                np.interp(s_m, grid, self.d2z_per_m))


def track_realisation(length_m: float, a_v_m_rad: float, omega_max_rad_m: float,
                      rng: np.random.Generator, *, omega_c_rad_m: float = OMEGA_C_RAD_M,
                      omega_r_rad_m: float = OMEGA_R_RAD_M,
                      feature_wavelength_m: float | None = None,
                      feature_amplitude_m: float = 0.0,
                      spatial_psd: SpatialPsd | None = None) -> TrackRealisation:
    """One track realisation of at least ``length_m`` (see the module docstring): ORE of
    level ``a_v_m_rad``, or ``spatial_psd`` (Omega in rad/m -> m^2/(rad/m)) when given."""
    if not length_m > 0:
        raise ParameterError("seconds", length_m, "the run must cover a positive distance")
    if not omega_max_rad_m > 0:
        raise ParameterError("rate_hz", omega_max_rad_m, "gives no spatial bandwidth")
    dx = math.pi / (16.0 * omega_max_rad_m)
    n = int(2 ** math.ceil(math.log2(length_m / dx + 2)))
    dom = 2 * math.pi / (n * dx)
    k = np.arange(n // 2 + 1)
    om = k * dom
    sig2 = np.zeros(om.size)
    inband = (k > 0) & (om <= omega_max_rad_m)
    if spatial_psd is None:
        sig2[inband] = ore_psd(om[inband], a_v_m_rad, omega_c_rad_m, omega_r_rad_m) * dom
    else:
        sig2[inband] = _checked_psd(spatial_psd, np.asarray(om[inband], dtype=np.float64)) * dom
    sd = np.sqrt(sig2)
    a = rng.standard_normal(om.size) * sd
    b = rng.standard_normal(om.size) * sd
    spec = (n / 2.0) * (a - 1j * b)
    spec[n // 2] = 0.0
    z = np.fft.irfft(spec, n)
    dz = np.fft.irfft(1j * om * spec, n)
    d2z = np.fft.irfft(-(om ** 2) * spec, n)
    if feature_wavelength_m is not None and feature_amplitude_m != 0.0:
        if not feature_wavelength_m > 0:
            raise ParameterError("feature_wavelength_m", feature_wavelength_m, "must be > 0 m")
        # whole number of periods on the periodic grid
        periods = max(1, round(n * dx / feature_wavelength_m))
        kf = 2 * math.pi * periods / (n * dx)
        phase = rng.uniform(0, 2 * math.pi)
        s = np.arange(n) * dx
        z = z + feature_amplitude_m * np.sin(kf * s + phase)
        dz = dz + feature_amplitude_m * kf * np.cos(kf * s + phase)
        d2z = d2z - feature_amplitude_m * kf ** 2 * np.sin(kf * s + phase)
    return TrackRealisation(dx_m=dx, z_m=z, dz=dz, d2z_per_m=d2z)


def _checked_psd(spatial_psd: SpatialPsd, om: NDArray[np.float64]) -> NDArray[np.float64]:
    s = np.asarray(spatial_psd(om), dtype=float)
    if s.shape != om.shape or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ParameterError("spectrum", getattr(spatial_psd, "name", spatial_psd),
                             "must give one finite value >= 0 per spatial frequency")
    return s


@dataclass(frozen=True, eq=False)
class SynthRecording:
    """Arrays of a synthetic recording (stamps in seconds of data time)."""

    imu_stamps_s: NDArray[np.float64]
    front_mps2: NDArray[np.float64]
    rear_mps2: NDArray[np.float64]
    speed_stamps_s: NDArray[np.float64]
    speed_mps: NDArray[np.float64]
    a_v_m_rad: float
    rate_hz: float
    car_length_m: float
    seed: int
    imu_speed_mps: NDArray[np.float64]
    front_z_m: NDArray[np.float64]
    rear_z_m: NDArray[np.float64]
    imu_stamps_ns: NDArray[np.int64]
    speed_stamps_ns: NDArray[np.int64]

    @property
    def start_stamp_s(self) -> float:
        return float(self.imu_stamps_s[0])


def load_speed_profile(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read a ``time_s,speed_mps`` CSV (header line optional)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DataError(f"{path}: cannot read speed profile: {exc}") from None
    rows: list[tuple[float, float]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        try:
            rows.append((float(parts[0]), float(parts[1])))
        except (ValueError, IndexError):
            if lineno == 1 or not rows:
                continue  # header
            raise DataError(f"{path}:{lineno}: expected 'time_s,speed_mps', got {line!r}")\
                from None
    if len(rows) < 1:
        raise DataError(f"{path}: no 'time_s,speed_mps' rows")
    arr = np.array(rows)
    t, v = arr[:, 0], arr[:, 1]
    if np.any(np.diff(t) <= 0):
        raise DataError(f"{path}: time_s must increase strictly")
    if np.any(~np.isfinite(v)) or np.any(v < 0):
        raise DataError(f"{path}: speed_mps must be finite and >= 0")
    return t, v


def synthesize(*, a_v_m_rad: float = ORE_MID_A_V_M_RAD, seconds: float = 90.0,
               rate_hz: float = 500.0, speed_mps: float | None = DEFAULT_SPEED_MPS,
               speed_profile: tuple[ArrayLike, ArrayLike] | None = None,
               noise_mps2: float = 0.02, seed: int = 0,
               car_length_m: float = DEFAULT_CAR_LENGTH_M,
               feature_wavelength_m: float | None = None, feature_amplitude_m: float = 0.0,
               dropouts: Sequence[tuple[float, float]] = (), speed_rate_hz: float = 10.0,
               start_stamp_s: float = DEFAULT_START_STAMP_S,
               omega_c_rad_m: float = OMEGA_C_RAD_M,
               omega_r_rad_m: float = OMEGA_R_RAD_M,
               spatial_psd: SpatialPsd | None = None) -> SynthRecording:
    """A synthetic recording: front/rear journal-box specific force and the speed.

    Parameters
    ----------
    a_v_m_rad : float
        ORE level of the track, m rad.
    seconds : float
        Duration, s.
    rate_hz : float
        IMU sample rate, Hz.
    speed_mps : float or None
        Constant speed, m/s (ignored when ``speed_profile`` is given).
    speed_profile : (times_s, speeds_mps) or None
        Piecewise-linear speed, times relative to the start; held outside its range.
    noise_mps2 : float
        Standard deviation of the white measurement noise, m/s^2.
    seed : int
        Seed of the track, phase and noise generator.
    car_length_m : float
        Distance between the front and rear journal boxes, m.
    feature_wavelength_m, feature_amplitude_m : float
        Optional periodic irregularity added to the ORE track, m.
    dropouts : sequence of (start_s, duration_s)
        IMU samples removed (both channels), times relative to the start.
    speed_rate_hz : float
        Rate of the speed samples, Hz.
    start_stamp_s : float
        Stamp of the first sample, s.
    spatial_psd : callable or None
        Track spectrum ``Omega (rad/m) -> S (m^2/(rad/m))`` instead of ORE (e.g. a
        :class:`~.spectra.PiecewisePowerLaw`); ``a_v_m_rad`` is then only recorded.
    """
    for name, value, lo in (("a_v_m_rad", a_v_m_rad, 0.0), ("seconds", seconds, 0.0),
                            ("rate_hz", rate_hz, 0.0), ("speed_rate_hz", speed_rate_hz, 0.0),
                            ("car_length_m", car_length_m, 0.0)):
        if not (math.isfinite(value) and value > lo):
            raise ParameterError(name, value, f"must be > {lo:g}")
    if not (math.isfinite(noise_mps2) and noise_mps2 >= 0):
        raise ParameterError("noise", noise_mps2, "must be >= 0 m/s^2")
    n = int(round(seconds * rate_hz))
    if n < 2:
        raise ParameterError("seconds", seconds, "gives fewer than two samples")
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    if speed_profile is not None:
        pt = np.asarray(speed_profile[0], dtype=float)
        pv = np.asarray(speed_profile[1], dtype=float)
        if pt.size == 0 or pt.shape != pv.shape:
            raise ParameterError("speed_profile", pt.size, "needs matching time/speed arrays")
        v = np.interp(t, pt, pv)
        accel = np.gradient(v, t)

        def speed_fn(tt: NDArray[np.float64]) -> NDArray[np.float64]:
            at: NDArray[np.float64] = np.interp(tt, pt, pv)
            return at
    else:
        if speed_mps is None or not (math.isfinite(speed_mps) and speed_mps > 0):
            raise ParameterError("speed_mps", speed_mps, "must be > 0 m/s")
        constant = float(speed_mps)
        v = np.full(n, constant)
        accel = np.zeros(n)

        def speed_fn(tt: NDArray[np.float64]) -> NDArray[np.float64]:
            full: NDArray[np.float64] = np.full(np.shape(tt), float(constant))
            return full
    if np.max(v) <= 0:
        raise ParameterError("speed_mps", float(np.max(v)), "the train never moves")
    # rear axle position; trapezoidal integration of v
    s = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / rate_hz)))
    v_max = float(np.max(v))
    omega_max = 2 * math.pi * 0.4 * rate_hz / v_max
    track = track_realisation(s[-1] + car_length_m + 10.0, a_v_m_rad, omega_max, rng,
                              omega_c_rad_m=omega_c_rad_m, omega_r_rad_m=omega_r_rad_m,
                              feature_wavelength_m=feature_wavelength_m,
                              feature_amplitude_m=feature_amplitude_m,
                              spatial_psd=spatial_psd)
    v2 = v * v
    out = []
    zs = []
    for pos in (s + car_length_m, s):  # front, rear
        z, dz, d2z = track.sample(pos)
        acc = d2z * v2 + dz * accel + G_MPS2
        if noise_mps2 > 0:
            acc = acc + rng.standard_normal(n) * noise_mps2
        out.append(acc)
        zs.append(z)
    keep = np.ones(n, dtype=bool)
    for start, duration in dropouts:
        if not (math.isfinite(start) and math.isfinite(duration) and duration > 0):
            raise ParameterError("dropout", f"{start}:{duration}", "needs START:DURATION > 0")
        keep &= ~((t >= start) & (t < start + duration))
    ns = max(1, int(math.floor(seconds * speed_rate_hz)))
    ts = np.arange(ns) / speed_rate_hz
    # integer nanosecond stamps (exact sample grid), and seconds derived from them
    start_ns = int(round(start_stamp_s * 1e9))
    imu_ns = start_ns + np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    spd_ns = start_ns + np.round(np.arange(ns) * (1e9 / speed_rate_hz)).astype(np.int64)
    return SynthRecording(
        imu_stamps_s=stamps.seconds(imu_ns[keep]), front_mps2=out[0][keep],
        rear_mps2=out[1][keep], speed_stamps_s=stamps.seconds(spd_ns),
        speed_mps=np.asarray(speed_fn(ts), dtype=np.float64),
        imu_stamps_ns=imu_ns[keep], speed_stamps_ns=spd_ns,
        a_v_m_rad=float(a_v_m_rad), rate_hz=float(rate_hz), car_length_m=float(car_length_m),
        seed=int(seed), imu_speed_mps=v[keep], front_z_m=zs[0][keep], rear_z_m=zs[1][keep])


@dataclass(frozen=True, eq=False)
class FixTrack:
    """GNSS fixes along a made-up line (``sensor_msgs/NavSatFix`` content)."""

    stamps_ns: NDArray[np.int64]
    latitude_deg: NDArray[np.float64]
    longitude_deg: NDArray[np.float64]
    altitude_m: NDArray[np.float64]
    distance_m: NDArray[np.float64]


def synth_fix(rec: SynthRecording, *, rate_hz: float = 1.0,
              origin_deg: tuple[float, float] = (52.0, 10.0), bearing_deg: float = 60.0,
              altitude_m: float = 100.0) -> FixTrack:
    """Fixes at ``rate_hz`` along a great circle from ``origin_deg`` at ``bearing_deg``,
    the distance being the integral of the true speed of ``rec`` from its first sample."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ParameterError("fix_rate_hz", rate_hz, "must be > 0 Hz")
    t = rec.imu_stamps_ns.astype(np.float64) / 1e9
    t0 = float(t[0])
    s = np.concatenate(([0.0], np.cumsum(0.5 * (rec.imu_speed_mps[1:] + rec.imu_speed_mps[:-1])
                                         * np.diff(t))))
    n = int(math.floor((float(t[-1]) - t0) * rate_hz)) + 1
    start_ns = int(rec.imu_stamps_ns[0])
    stamps = start_ns + np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    dist = np.interp((stamps - start_ns) / 1e9, t - t0, s)
    lat, lon = destination(origin_deg[0], origin_deg[1], bearing_deg, dist)
    return FixTrack(stamps_ns=stamps, latitude_deg=lat, longitude_deg=lon,
                    altitude_m=np.full(n, float(altitude_m)), distance_m=dist)
