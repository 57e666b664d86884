"""``beam-comfort synth OUT``: a synthetic rosbag2 recording of a known track.

Topics: ``/journal_box/front/imu`` and ``/journal_box/rear/imu`` (``sensor_msgs/msg/Imu``,
``linear_acceleration.z`` = specific force, frame ids ``journal_box_front`` /
``journal_box_rear``) and ``/speed`` (``geometry_msgs/msg/TwistStamped``, frame id
``base_link``, 10 Hz). Header stamp = log time = acquisition time. The arrays come from
:func:`beam_comfort_ros.core.synth.synthesize`.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: the frame ids of the messages synth writes, by stream (the topics are the registry's)
FRAMES = {"front": "journal_box_front", "rear": "journal_box_rear", "speed": "base_link",
          "fix": "gnss"}


def _dropout(text: str) -> tuple[float, float]:
    start, sep, duration = text.partition(":")
    try:
        if not sep:
            raise ValueError
        out = (float(start), float(duration))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:DURATION in seconds, got {text!r}")\
            from None
    if out[1] <= 0:
        raise argparse.ArgumentTypeError(f"dropout duration must be > 0 s, got {text!r}")
    return out


def _positions(text: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected positions X,... in metres, got {text!r}")\
            from None
    if not out:
        raise argparse.ArgumentTypeError(f"expected at least one position, got {text!r}")
    return out


#: parameter groups synth takes from --set: the car the car-body channels are computed with
CAR_GROUPS = ("car", "suspension", "structure")
#: most IMU samples per channel (and fixes) synth writes: it holds about 2 kB per sample in
#: memory (the track grid, the channels and their messages), so 5e6 need about 10 GB
MAX_SAMPLES = 5_000_000
#: defaults of the options whose product bounds the size of the recording
DEFAULT_SECONDS = 90.0
DEFAULT_RATE_HZ = 500.0
#: defaults of the ``/fix`` options (taken only with ``--fix``)
DEFAULT_FIX_RATE_HZ = 1.0
DEFAULT_FIX_ORIGIN_DEG = (52.0, 10.0)
DEFAULT_FIX_BEARING_DEG = 60.0


def body_topic(index: int) -> str:
    """Topic of the car-body accelerometer ``index`` (as recorded)."""
    from ..core import streams as registry

    return registry.stream(registry.car_body_name(index)).bag_topic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth", help="write a synthetic recording of a known ORE track",
        description="Synthesise front/rear journal-box accelerations over a random ORE B176 "
        "track realisation (rear = front delayed by l/v) and the train speed, and write "
        "them as a rosbag2 (MCAP) bag.")
    p.add_argument("out", metavar="OUT", help="bag directory to create, new or empty (or "
                   ".mcap file with --bare-mcap); an existing bag only with --overwrite")
    p.add_argument("--a-v", type=float, default=None, metavar="X",
                   help="ORE track level A_v, m rad, of --spectrum ore (default 6e-7, ORE "
                   "mid); refused with another --spectrum")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed-mps", type=float, default=None, metavar="V",
                       help="constant speed, m/s (default 83.333 = 300 km/h)")
    speed.add_argument("--speed-profile", metavar="FILE", default=None,
                       help="CSV time_s,speed_mps (piecewise linear, held outside its range)")
    p.add_argument("--seconds", type=float, default=DEFAULT_SECONDS, metavar="T",
                   help=f"duration, s (default {DEFAULT_SECONDS:g})")
    p.add_argument("--rate-hz", type=float, default=DEFAULT_RATE_HZ, metavar="F",
                   help=f"IMU sample rate, Hz (default {DEFAULT_RATE_HZ:g}); --seconds times "
                   f"--rate-hz at most {MAX_SAMPLES:.0e} samples")
    p.add_argument("--noise", type=float, default=0.02, metavar="X",
                   help="white measurement noise, m/s^2 rms (default 0.02)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("--car-length-m", type=float, default=None, metavar="L",
                   help="distance between the journal boxes, m (default 13)")
    p.add_argument("--feature-wavelength-m", type=float, default=None, metavar="W",
                   help="add a periodic irregularity of this wavelength, m")
    p.add_argument("--feature-amplitude-m", type=float, default=0.0, metavar="A",
                   help="amplitude of the periodic irregularity, m (default 0)")
    p.add_argument("--dropout", type=_dropout, action="append", default=[],
                   metavar="START:DURATION", help="remove the IMU samples of this time span "
                   "(s from the start; it must overlap the --seconds of the recording); "
                   "repeatable")
    p.add_argument("--start-stamp", type=float, default=None, metavar="S",
                   help="stamp of the first sample, s since the epoch (default 1.7e9)")
    add_track_options(p)
    p.add_argument("--body-positions", type=_positions, default=None, metavar="X,...",
                   help="add car-body accelerometers car_body/imu_<i> at these positions "
                   "(m from the front support), computed from the car-body model")
    p.add_argument("--body-noise", type=float, default=None, metavar="X",
                   help="white noise of the car-body channels, m/s^2 rms (default: --noise)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                   help="car parameter of the car-body channels (car.*, suspension.*, "
                   "structure.*); repeatable; needs --body-positions")
    p.add_argument("--bare-mcap", action="store_true",
                   help="write a single .mcap file instead of a bag directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace OUT if it holds a bag (a directory of metadata.yaml and .mcap "
                   "files, or the .mcap file with --bare-mcap)")
    p.set_defaults(func=run)


def _lat_lon(text: str) -> tuple[float, float]:
    lat, sep, lon = text.partition(",")
    try:
        if not sep:
            raise ValueError
        out = (float(lat), float(lon))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    if not (abs(out[0]) <= 90 and abs(out[1]) <= 180):
        raise argparse.ArgumentTypeError(f"LAT,LON out of range: {text!r}")
    return out


def add_track_options(p: argparse.ArgumentParser) -> None:
    """``--spectrum`` (the track spectrum) and ``--fix`` (a NavSatFix topic)."""
    p.add_argument("--spectrum", nargs="+", default=["ore"], metavar="FORM",
                   help="track spectrum: 'ore' (ORE B176 of level --a-v, the default), "
                   "'power-law FILE' (a CSV whose first row is omega_rad_m,exponent,"
                   "psd_m2_rad_m, then omega_rad_m,exponent rows in increasing omega; each "
                   "row starts a piece S ~ Omega^-exponent, so a falling spectrum has "
                   "positive exponents; psd_m2_rad_m is S at the first omega in m^2/(rad/m); "
                   "an optional header line and # comments) or a published form by name: "
                   "ore-low, ore-mid, ore-high, fra-4, fra-5, fra-6, china-hsr")
    p.add_argument("--fix", action="store_true",
                   help="also write /fix (sensor_msgs/NavSatFix) along a made-up "
                   "great circle (latitude/longitude integrate the speed)")
    # default None: an option given without --fix is refused, even at its default value
    p.add_argument("--fix-rate-hz", type=float, default=None, metavar="F",
                   help=f"fix rate, Hz (default {DEFAULT_FIX_RATE_HZ:g}); needs --fix")
    p.add_argument("--fix-origin", type=_lat_lon, default=None, metavar="LAT,LON",
                   help="first fix, degrees (default "
                   f"{DEFAULT_FIX_ORIGIN_DEG[0]:g},{DEFAULT_FIX_ORIGIN_DEG[1]:g}); needs --fix")
    p.add_argument("--fix-bearing-deg", type=float, default=None, metavar="DEG",
                   help="direction of the line, degrees clockwise from north (default "
                   f"{DEFAULT_FIX_BEARING_DEG:g}); needs --fix")


def spectrum_from_args(words: list[str]) -> Any:
    """``--spectrum`` words -> a spectrum callable, or None for ORE of level --a-v."""
    from ..core.errors import ParameterError
    from ..core.spectra import load_power_law_csv, named_spectrum

    if words == ["ore"]:
        return None
    if words[0] == "power-law":
        if len(words) != 2:
            raise ParameterError("--spectrum", " ".join(words), "expected 'power-law FILE'")
        return load_power_law_csv(words[1])
    if len(words) != 1:
        raise ParameterError("--spectrum", " ".join(words),
                             "expected ore, power-law FILE or one name")
    return named_spectrum(words[0])


def write_bag(rec: Any, out: Path, *, bare_mcap: bool = False,
              overwrite: bool = False, fix: Any = None, body: Any = None,
              renames: Mapping[str, str] | None = None) -> Path:
    """Write a :class:`~beam_comfort_ros.core.synth.SynthRecording` as a bag (and a
    :class:`~beam_comfort_ros.core.synth.FixTrack` on ``/fix`` when given); return its
    path. ``body`` (a :class:`~beam_comfort_ros.core.car_body_synth.CarBodyChannels`) adds
    the car-body accelerometers ``/car_body/imu_<i>`` (frame ids ``car_body_<i>``).
    ``renames`` writes a topic under another name (``{"/journal_box/front/imu":
    "/imu/front"}``), its messages unchanged."""
    import numpy as np

    from ..bag.cdr import encode_imu_batch, encode_twist_stamped_batch
    from ..bag.writer import BagWriter
    from ..core import streams as registry

    front, rear, speed, fix_topic = (registry.stream(n).bag_topic
                                     for n in ("front", "rear", "speed", "fix"))

    imu_ns = np.asarray(rec.imu_stamps_ns, dtype=np.int64)
    spd_ns = np.asarray(rec.speed_stamps_ns, dtype=np.int64)
    streams = [
        (front, imu_ns, encode_imu_batch(imu_ns, FRAMES["front"], rec.front_mps2)),
        (rear, imu_ns, encode_imu_batch(imu_ns, FRAMES["rear"], rec.rear_mps2)),
        (speed, spd_ns, encode_twist_stamped_batch(spd_ns, FRAMES["speed"], rec.speed_mps)),
    ]
    topics = [(front, registry.IMU_TYPE), (rear, registry.IMU_TYPE),
              (speed, registry.TWIST_STAMPED_TYPE)]
    if body is not None:
        body_ns = np.asarray(body.stamps_ns, dtype=np.int64)
        for i in range(len(body.positions_m)):
            streams.append((body_topic(i), body_ns,
                            encode_imu_batch(body_ns, f"car_body_{i}", body.accel_mps2[i])))
            topics.append((body_topic(i), registry.IMU_TYPE))
    if fix is not None:
        from ..bag.navsat import NAVSATFIX_TYPE, encode_navsatfix

        fix_ns = np.asarray(fix.stamps_ns, dtype=np.int64)
        streams.append((fix_topic, fix_ns, [
            encode_navsatfix(int(t), FRAMES["fix"], la, lo, al)
            for t, la, lo, al in zip(fix_ns.tolist(), fix.latitude_deg.tolist(),
                                     fix.longitude_deg.tolist(), fix.altitude_m.tolist(),
                                     strict=True)]))
        topics.append((fix_topic, NAVSATFIX_TYPE))
    # one time-ordered sequence over the topics (stable: front, rear, speed, body, fix at a tie)
    times = np.concatenate([s[1] for s in streams])
    which = np.concatenate([np.full(s[1].size, i) for i, s in enumerate(streams)])
    index = np.concatenate([np.arange(s[1].size) for s in streams])
    order = np.lexsort((which, times))
    renames = renames or {}
    with BagWriter(out, bare_mcap=bare_mcap, overwrite=overwrite) as bag:
        for name, msgtype in topics:
            bag.add_topic(renames.get(name, name), msgtype)
        names = [renames.get(s[0], s[0]) for s in streams]
        datas = [s[2] for s in streams]
        write = bag.write
        for w, i, t in zip(which[order].tolist(), index[order].tolist(),
                           times[order].tolist(), strict=True):
            write(names[w], datas[w][i], t)
    return out


def fix_options(args: argparse.Namespace) -> tuple[float, tuple[float, float], float]:
    """``(rate_hz, (lat_deg, lon_deg), bearing_deg)`` of ``/fix``: the options given, the
    defaults for the others."""
    return (DEFAULT_FIX_RATE_HZ if args.fix_rate_hz is None else args.fix_rate_hz,
            DEFAULT_FIX_ORIGIN_DEG if args.fix_origin is None else args.fix_origin,
            DEFAULT_FIX_BEARING_DEG if args.fix_bearing_deg is None else args.fix_bearing_deg)


def check_options(args: argparse.Namespace) -> None:
    """Check the options that would otherwise fail deep in the synthesis, or be ignored, by
    option name.

    ``--seconds`` and ``--rate-hz`` must be finite and positive and give at most
    :data:`MAX_SAMPLES` samples per channel (``--fix-rate-hz`` at most as many fixes);
    ``--seed`` must be >= 0; ``--start-stamp`` must keep every stamp of the recording
    within [0, :data:`~beam_comfort_ros.core.stamps.SEC_MAX`] s (builtin_interfaces/Time
    holds int32 seconds). Options the recording would not use are refused: ``--fix-rate-hz``,
    ``--fix-origin`` and ``--fix-bearing-deg`` without ``--fix``, ``--a-v`` with a
    ``--spectrum`` other than ``ore`` (the others have their own level), and a ``--dropout``
    that starts at or after the end of the recording or ends at or before its start.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options of ``beam-comfort synth``.

    Raises
    ------
    ParameterError
        Naming the option and its value.
    """
    import math

    from ..core.errors import ParameterError

    for option, value, unit in (("--seconds", args.seconds, "s"),
                                ("--rate-hz", args.rate_hz, "Hz")):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(option, value, f"must be a finite number > 0 {unit}")
    samples = args.seconds * args.rate_hz
    if samples > MAX_SAMPLES:
        option, value = (("--rate-hz", args.rate_hz) if args.rate_hz > DEFAULT_RATE_HZ
                         else ("--seconds", args.seconds))
        raise ParameterError(option, value,
                             f"{args.seconds:g} s at {args.rate_hz:g} Hz is {samples:.3g} "
                             f"samples per channel, more than the {MAX_SAMPLES:.0e} synth "
                             f"writes (lower --seconds or --rate-hz)")
    if not args.fix:
        for option, value in (("--fix-rate-hz", args.fix_rate_hz),
                              ("--fix-origin", args.fix_origin),
                              ("--fix-bearing-deg", args.fix_bearing_deg)):
            if value is not None:
                shown = f"{value[0]:g},{value[1]:g}" if isinstance(value, tuple) else value
                raise ParameterError(option, shown, "sets the /fix topic, which only --fix "
                                     "writes (add --fix, or drop the option)")
    else:
        rate = fix_options(args)[0]
        if not (math.isfinite(rate) and rate > 0):
            raise ParameterError("--fix-rate-hz", rate, "must be a finite number > 0 Hz")
        if args.seconds * rate > MAX_SAMPLES:
            raise ParameterError("--fix-rate-hz", rate,
                                 f"{args.seconds:g} s at {rate:g} Hz is "
                                 f"{args.seconds * rate:.3g} fixes, more than the "
                                 f"{MAX_SAMPLES:.0e} synth writes")
    if args.seed < 0:
        raise ParameterError("--seed", args.seed, "must be an integer >= 0")
    wavelength, amplitude = args.feature_wavelength_m, args.feature_amplitude_m
    if (wavelength is None) != (amplitude == 0):
        option, value = (("--feature-amplitude-m", amplitude) if wavelength is None
                         else ("--feature-wavelength-m", wavelength))
        raise ParameterError(option, value, "the periodic irregularity needs both "
                             "--feature-wavelength-m and a non-zero --feature-amplitude-m")
    if args.a_v is not None and args.spectrum != ["ore"]:
        raise ParameterError("--a-v", args.a_v, f"sets the level of --spectrum ore only; "
                             f"--spectrum {' '.join(args.spectrum)} has its own (drop --a-v, "
                             f"or use --spectrum ore)")
    for start, duration in args.dropout:
        if start >= args.seconds or start + duration <= 0:
            raise ParameterError("--dropout", f"{start:g}:{duration:g}",
                                 f"lies outside the {args.seconds:g} s recording "
                                 f"([0, {args.seconds:g}) s from its start), so it would "
                                 f"remove no sample")
    if args.start_stamp is not None:
        from ..core.stamps import SEC_MAX

        latest = SEC_MAX - args.seconds
        if not (math.isfinite(args.start_stamp) and 0 <= args.start_stamp <= latest):
            raise ParameterError("--start-stamp", args.start_stamp,
                                 f"must be a number of seconds since the epoch within "
                                 f"[0, {latest:.0f}], so that every stamp of the "
                                 f"{args.seconds:g} s recording fits builtin_interfaces/Time "
                                 f"(int32 seconds)")


def check_out(out: Path, *, bare_mcap: bool = False, overwrite: bool = False) -> None:
    """Check that synth may write ``OUT`` before it synthesises anything.

    A bag directory must be new or empty, or hold a bag (``metadata.yaml`` and ``.mcap``
    files only) that ``--overwrite`` replaces; with ``--bare-mcap`` the file must be new,
    or replaced with ``--overwrite``.

    Parameters
    ----------
    out : Path
        ``OUT`` as given.
    bare_mcap, overwrite : bool
        ``--bare-mcap`` and ``--overwrite``.

    Raises
    ------
    ParameterError
        Naming ``OUT``, what is in the way and how to proceed.
    """
    from ..core.errors import ParameterError

    if not (out.exists() or out.is_symlink()):
        return
    if bare_mcap:
        if out.is_dir():
            raise ParameterError("OUT", str(out), "is a directory; --bare-mcap writes one .mcap "
                                 "file (name a file, or drop --bare-mcap)")
        if not overwrite:
            raise ParameterError("OUT", str(out), "already exists; choose another path or "
                                 "pass --overwrite to replace it")
        return
    if not out.is_dir():
        raise ParameterError("OUT", str(out), "is a file, not a bag directory; choose another "
                             "path or remove it")
    try:
        entries = sorted(e.name for e in out.iterdir())
    except OSError as exc:
        raise ParameterError("OUT", str(out), f"cannot be listed ({exc.strerror}); choose "
                             "another path") from None
    if not entries:
        return  # an empty directory is taken as a new one
    from ..bag.writer import foreign_entries
    from .replay import listed_names

    others = foreign_entries(out)
    if others:
        raise ParameterError("OUT", str(out), f"directory is in use and holds files that are "
                             f"not a bag's ({listed_names(others)}), so --overwrite cannot "
                             f"replace it either; choose another path or remove them")
    if not overwrite:
        raise ParameterError("OUT", str(out), f"holds a bag ({listed_names(entries)}); choose "
                             "another path or pass --overwrite to replace it")


def speed_warning(rec: Any, args: argparse.Namespace) -> str | None:
    """The warning line when the recorded speed exceeds what the estimator takes, else None.

    Segments faster than :data:`~beam_comfort_ros.core.params.MAX_SPEED_MPS` are dropped
    (``"high_speed"``) when the recording is replayed: with ``--speed-mps`` above it the
    recording gives no estimate at all. A warning, not an error: such a recording tests
    that drop.

    Parameters
    ----------
    rec : SynthRecording
        The synthesised recording (its ``/speed`` samples are checked).
    args : argparse.Namespace
        The parsed options of ``beam-comfort synth``.

    Returns
    -------
    str or None
        ``beam-comfort synth: warning: ...`` naming the option, the speed and the limit.
    """
    import numpy as np

    from ..core.params import MAX_SPEED_MPS

    speeds = np.asarray(rec.speed_mps, dtype=float)
    if not speeds.size or not float(np.max(speeds)) > MAX_SPEED_MPS:
        return None
    limit = (f"above {MAX_SPEED_MPS:g} m/s ({MAX_SPEED_MPS * 3.6:g} km/h), the highest speed "
             f"the estimator takes")
    if args.speed_profile is None:
        return (f"beam-comfort synth: warning: --speed-mps {float(speeds[0]):g} m/s is {limit}: "
                f"replay drops every segment (high_speed) and gives no estimate for this "
                f"recording")
    peak = int(np.argmax(speeds))
    when = float(rec.speed_stamps_s[peak] - rec.speed_stamps_s[0])
    above = int(np.count_nonzero(speeds > MAX_SPEED_MPS))
    return (f"beam-comfort synth: warning: --speed-profile {args.speed_profile}: /speed "
            f"reaches {float(speeds[peak]):g} m/s at {when:g} s, {limit}: replay drops the "
            f"segments faster than that (high_speed; {above} of {speeds.size} speed samples)")


def run(args: argparse.Namespace) -> int:
    import sys
    import time

    from ..core.synth import DEFAULT_START_STAMP_S, load_speed_profile, synth_fix, synthesize

    t0 = time.monotonic()
    check_options(args)
    check_out(Path(args.out), bare_mcap=args.bare_mcap, overwrite=args.overwrite)
    profile = load_speed_profile(args.speed_profile) if args.speed_profile else None
    spectrum = spectrum_from_args(args.spectrum)
    kwargs: dict[str, Any] = dict(
        seconds=args.seconds, rate_hz=args.rate_hz,
        speed_profile=profile, noise_mps2=args.noise, seed=args.seed,
        feature_wavelength_m=args.feature_wavelength_m,
        feature_amplitude_m=args.feature_amplitude_m, dropouts=args.dropout,
        start_stamp_s=DEFAULT_START_STAMP_S if args.start_stamp is None else args.start_stamp,
        spatial_psd=spectrum)
    # options not given take synthesize's defaults (those of the settings)
    for key, given in (("a_v_m_rad", args.a_v), ("speed_mps", args.speed_mps),
                       ("car_length_m", args.car_length_m)):
        if given is not None:
            kwargs[key] = given
    body = None
    if args.body_positions is None:
        if args.sets or args.body_noise is not None:
            from ..core.errors import ParameterError

            raise ParameterError("--set", args.sets or args.body_noise,
                                 "car parameters and --body-noise need --body-positions")
        rec = synthesize(**kwargs)
    else:
        rec, body = _with_body(args, kwargs)
    warning = speed_warning(rec, args)
    if warning is not None:
        print(warning, file=sys.stderr)
    fix = None
    if args.fix:
        rate, origin, bearing = fix_options(args)
        fix = synth_fix(rec, rate_hz=rate, origin_deg=origin, bearing_deg=bearing)
    out = write_bag(rec, Path(args.out), bare_mcap=args.bare_mcap, overwrite=args.overwrite,
                    fix=fix, body=body)
    n = rec.imu_stamps_s.size
    if body is not None:
        print(f"beam-comfort synth: car-body channels at x = "
              f"{', '.join(f'{x:g}' for x in body.positions_m)} m "
              f"(pre-roll {body.preroll_s:g} s)", file=sys.stderr)
    print(f"beam-comfort synth: wrote {out} ({n} samples x 2 journal boxes at "
          f"{rec.rate_hz:g} Hz, {rec.speed_mps.size} speed samples, "
          + (f"A_v = {rec.a_v_m_rad:g} m rad" if spectrum is None else spectrum.name)
          + (f", {fix.stamps_ns.size} fixes" if fix is not None else "")
          + f", seed {rec.seed}) in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


def _with_body(args: argparse.Namespace, kwargs: dict[str, Any]) -> tuple[Any, Any]:
    """The recording and its car-body channels for ``--body-positions`` and ``--set``."""
    import math

    from ..core.car_body_synth import synthesize_with_car_body
    from ..core.errors import ParameterError
    from ..core.params import PARAMETERS, Settings, parse_assignment

    values: dict[str, str] = {}
    for text in args.sets:
        name, value = parse_assignment(text)
        if name.split(".")[0] not in CAR_GROUPS:
            raise ParameterError(name, value, "synth takes only car parameters ("
                                 + ", ".join(g + ".*" for g in CAR_GROUPS) + ")")
        values[name] = value
    if "car.length_m" in values:
        given = PARAMETERS["car.length_m"].coerce(values["car.length_m"])
        if args.car_length_m is not None and given != args.car_length_m:
            raise ParameterError("car.length_m", values["car.length_m"],
                                 f"disagrees with --car-length-m {args.car_length_m:g}")
    elif args.car_length_m is not None:
        values["car.length_m"] = str(args.car_length_m)
    settings = Settings().replace(values)
    length = settings.car.length_m
    for x in args.body_positions:
        if not (math.isfinite(x) and 0 <= x <= length):
            raise ParameterError("--body-positions", ",".join(f"{v:g}" for v in
                                                              args.body_positions),
                                 f"every position must lie within the car [0, {length:g}] m "
                                 f"(its length from --car-length-m or --set car.length_m), "
                                 f"{x:g} m does not")
    kwargs.pop("car_length_m", None)
    return synthesize_with_car_body(settings, args.body_positions,
                                    body_noise_mps2=args.body_noise, **kwargs)
