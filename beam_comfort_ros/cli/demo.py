"""``beam-comfort demo [--out DIR]``: the live node on the bundled recording, then the paper's
car at 300 km/h on an ORE-mid track.

Live part: in its own ROS domain (``ROS_DOMAIN_ID``, default 62) with discovery confined to
this machine, the node, the monitor and the player run as separate processes; the bundled
recording ``bags/ore_mid_300kmh`` is played to the node over DDS while the monitor shows its
outputs; when the player is done all children are stopped with SIGINT and a summary is
printed: the final A_v with its 95 % interval against the recording's true A_v, and the c_I
table with EN 12299 classes. Logs go to ``DIR/live``.

Model part: prints the predicted comfort profile (position, c_I, EN 12299 class) and writes
the paper's figures to ``DIR/figures``.

Car-body part: a synthetic recording with car-body accelerometers of a car unlike the
configured one is replayed twice (configured car, ``car_body.use_identified``); measured
and predicted c_I and N_MV are printed side by side with the identified car
(``DIR/car_body``). :func:`format_profile_table` and
:func:`print_profile` are the reusable parts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from ..core import topics
from ..core.params import Settings
from ..core.track_spectrum import ORE_MID_A_V_M_RAD

if TYPE_CHECKING:
    from ..ros.conversions import EstimateReading, ProfileReading


def format_profile_table(positions_m: list[float] | tuple[float, ...],
                         comfort_index: list[float] | tuple[float, ...],
                         title: str = "", extra: dict[str, list[float]] | None = None) -> str:
    """Text table of a comfort profile: position, c_I, EN 12299 class.

    Parameters
    ----------
    positions_m, comfort_index : sequence of float
        Positions (m) and c_I at each.
    title : str
        Optional first line.
    extra : dict, optional
        More c_I columns (for example ``{"c_I ORE fit": [...]}``), shown after c_I.
    """
    from ..core.weighting import comfort_class

    extra = extra or {}
    head = f"{'x [m]':>8} {'c_I':>8} " + "".join(f"{k:>18} " for k in extra) + "EN 12299 class"
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for i, (x, c) in enumerate(zip(positions_m, comfort_index, strict=True)):
        cols = "".join(f"{v[i]:18.3f} " for v in extra.values())
        lines.append(f"{x:8.3f} {c:8.3f} {cols}{comfort_class(c)}")
    lines.append("c_I = 6 x rms of the W_b-weighted vertical acceleration (m/s^2); the paper's "
                 "index, not EN 12299 N_MV.")
    return "\n".join(lines)


def print_profile(positions_m: list[float] | tuple[float, ...],
                  comfort_index: list[float] | tuple[float, ...], title: str = "",
                  stream: TextIO | None = None, **kwargs: object) -> None:
    """Print :func:`format_profile_table` to ``stream`` (standard output by default)."""
    print(format_profile_table(positions_m, comfort_index, title, **kwargs),  # type: ignore
          file=stream if stream is not None else sys.stdout)


def demo_settings() -> Settings:
    """The paper's Table 1 car (f3 = 8 Hz, eta = 0.01) at 300 km/h on ORE mid (the default
    track level): the settings of the paper's figures."""
    from .figures import paper_settings

    return paper_settings()


def run_model_demo(out_dir: Path | None, stream: TextIO | None = None) -> int:
    """Print the demo profile and write the figures to ``out_dir / "figures"``."""
    from ..core.model import comfort_profile

    settings = demo_settings()
    profile = comfort_profile(settings)
    print_profile(profile.positions_m, profile.comfort_index,
                  title="Predicted comfort, paper's car (l = 13 m, m = 13 370 kg, f_b = 1.3 Hz, "
                  "f3 = 8 Hz, eta = 0.01), 300 km/h, ORE mid (A_v = 0.6 um rad)",
                  stream=stream)
    if out_dir is not None:
        from .figures import write_figures

        fig_dir = Path(out_dir) / "figures"
        written = write_figures(fig_dir)
        print(f"wrote {len(written)} figures to {fig_dir}", file=stream or sys.stdout)
    return 0


#: The car of the car-body part: unlike the paper's (f3, eta, f_b, xi_b all changed).
CAR_BODY_DEMO_CAR = {"structure.first_bending_frequency_hz": 10.5, "structure.loss_factor": 0.02,
                     "suspension.bounce_frequency_hz": 1.1, "suspension.damping_ratio": 0.08}
CAR_BODY_DEMO_POSITIONS_M = (1.5, 6.5, 11.5)


def run_car_body_demo(out_dir: Path, stream: TextIO | None = None,
                      seconds: float = 150.0) -> int:
    """Car-body accelerometers: a synthetic recording of a car unlike the configured one,
    replayed with the configured car and with ``car_body.use_identified``; prints measured
    beside predicted c_I and the identified car against the truth."""
    from ..core.car_body_synth import synthesize_with_car_body
    from .replay import replay
    from .synth import write_bag

    out = stream if stream is not None else sys.stdout
    truth = Settings().replace(CAR_BODY_DEMO_CAR)
    rec, body = synthesize_with_car_body(truth, CAR_BODY_DEMO_POSITIONS_M, seconds=seconds,
                                         rate_hz=500.0, seed=12)
    bag = write_bag(rec, Path(out_dir) / "car_body_bag", overwrite=True, body=body)
    base = Settings().replace({"car_body.positions_m": CAR_BODY_DEMO_POSITIONS_M})
    runs = {}
    for label, use in (("configured car", False), ("identified car", True)):
        runs[label] = replay(bag, Path(out_dir) / f"car_body_{'ident' if use else 'config'}",
                             base.replace({"car_body.use_identified": use}),
                             plots=False).summary
    final = runs["configured car"]["final"]
    print("Car-body accelerometers: measured beside predicted c_I (synthetic car f3 = "
          "10.5 Hz, eta = 0.02, f_b = 1.1 Hz, xi_b = 0.08; configured: the paper's)", file=out)
    print(f"  {'x [m]':>6}  {'measured':>9}  {'configured car':>14}  {'identified car':>14}  "
          f"{'N_MV measured':>13}  {'N_MV identified car':>19}", file=out)
    ident_final = runs["identified car"]["final"]
    for i, x in enumerate(CAR_BODY_DEMO_POSITIONS_M):
        print(f"  {x:6.2f}  {final['comfort_index_measured'][i]:9.3f}  "
              f"{final['comfort_index_predicted_car_body'][i]:14.3f}  "
              f"{ident_final['comfort_index_predicted_car_body'][i]:14.3f}  "
              f"{ident_final['n_mv_vertical_measured'][i]:13.3f}  "
              f"{ident_final['n_mv_vertical_predicted'][i]:19.3f}", file=out)
    for name, entry in runs["identified car"]["identified"].items():
        lo, hi = entry["ci95"]
        value = "not identified: " + entry["reason"] if entry["value"] is None else (
            f"{entry['value']:.4g}  95 % [{lo:.4g}, {hi:.4g}]")
        print(f"  identified {name} = {value}  (true {CAR_BODY_DEMO_CAR[name]:g})", file=out)
    return 0


#: The bundled recording (bags/README.md) and the A_v it was synthesised with.
BUNDLED_BAG = Path(__file__).resolve().parents[2] / "bags" / "ore_mid_300kmh"
BUNDLED_TRUE_A_V_M_RAD = ORE_MID_A_V_M_RAD
DEFAULT_DOMAIN_ID = "62"


def demo_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The children's environment: discovery on this machine only, the demo's own domain
    (``ROS_DOMAIN_ID`` if set, else 62), the environment's prefix for the message files."""
    import os

    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.setdefault("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


class _Outputs:
    """The demo's own subscriber to the node's outputs (latest profile and estimate)."""

    def __init__(self, domain_id: int) -> None:
        import threading

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        from ..ros.qos import output_qos

        self.profile: ProfileReading | None = None
        self.estimate: EstimateReading | None = None
        self.count = 0
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("beam_comfort_demo", context=self.ctx,
                                      start_parameter_services=False)
        self.node.create_subscription(JointState, topics.bag_topic(topics.PROFILE),
                                      self._on_profile,
                                      output_qos(depth=100))
        self.node.create_subscription(JointState, topics.bag_topic(topics.ESTIMATE),
                                      self._on_estimate,
                                      output_qos(depth=100))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_profile(self, msg) -> None:
        from ..ros.conversions import profile_from_msg

        self.profile = profile_from_msg(msg)
        self.count += 1

    def _on_estimate(self, msg) -> None:
        from ..ros.conversions import estimate_from_msg

        self.estimate = estimate_from_msg(msg)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.thread.join(5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _input_counts(bag: Path) -> str:
    """``"front N, rear M, speed K"``: the input messages a recording holds."""
    from ..bag.storage import open_bag
    from .replay import DEFAULT_FRONT_TOPIC, DEFAULT_REAR_TOPIC, DEFAULT_SPEED_TOPIC

    recorded = open_bag(bag).topics
    counts = {name: recorded[t].message_count if t in recorded else 0 for name, t in (
        ("front", DEFAULT_FRONT_TOPIC), ("rear", DEFAULT_REAR_TOPIC),
        ("speed", DEFAULT_SPEED_TOPIC))}
    return ", ".join(f"{name} {n}" for name, n in counts.items())


def _stop(proc, timeout_s: float = 15.0) -> int:
    """SIGINT, wait; SIGTERM as a second try."""
    import signal
    import subprocess

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGTERM)
    return proc.wait(timeout=timeout_s)


def run_live_demo(bag: Path, out_dir: Path, rate: float, true_a_v_m_rad: float | None,
                  stream: TextIO | None = None) -> int:
    """Node and player as separate processes over localhost DDS, with the monitor showing.

    Returns 0 when the node's outputs came, 1 otherwise.
    """
    import os
    import subprocess
    import time

    stream = stream if stream is not None else sys.stdout
    env = demo_environment()
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                           "AMENT_PREFIX_PATH")})
    out_dir.mkdir(parents=True, exist_ok=True)
    cli = [sys.executable, "-m", "beam_comfort_ros.cli.main"]
    tty = bool(getattr(stream, "isatty", lambda: False)())
    print(f"live demo: node + player of {bag} at x{rate:g} over DDS (ROS_DOMAIN_ID="
          f"{env['ROS_DOMAIN_ID']}, localhost only); logs in {out_dir}", file=stream)
    stream.flush()
    outputs = _Outputs(int(env["ROS_DOMAIN_ID"]))
    procs: list = []
    logs = []
    try:
        node_log = open(out_dir / "node.log", "wb")  # noqa: SIM115 (closed below)
        logs.append(node_log)
        node = subprocess.Popen([*cli, "node"], env=env, stdout=node_log,
                                stderr=subprocess.STDOUT)
        procs.append(node)
        monitor_args = [*cli, "monitor"] + ([] if tty else ["--period", "5"])
        monitor = subprocess.Popen(monitor_args, env=env, stdout=stream if tty else None)
        procs.append(monitor)
        play_log = open(out_dir / "play.log", "wb")  # noqa: SIM115
        logs.append(play_log)
        play = subprocess.Popen([*cli, "play", str(bag), "--rate", str(rate),
                                 "--wait-for-subscribers", "20", "--quiet"], env=env,
                                stdout=play_log, stderr=subprocess.STDOUT)
        procs.append(play)
        play_code = play.wait()
        time.sleep(1.5)  # the last boundary settles and is published
    except KeyboardInterrupt:
        play_code = 130
    finally:
        for proc in reversed(procs):
            _stop(proc)
        outputs.close()
        for fh in logs:
            fh.close()
    node_lines = (out_dir / "node.log").read_text(errors="replace").strip().splitlines()
    print("", file=stream)
    print("=" * 78, file=stream)
    if node_lines:
        print(node_lines[-1], file=stream)
    print(f"the recording holds {_input_counts(bag)} messages (the journal boxes travel "
          "with best-effort sensor QoS, as from a DAQ: a sample lost on the way shows in the "
          "line above, and the Welch segments around it are dropped as a gap)", file=stream)
    if play_code != 0:
        print(f"player exit code {play_code} (see {out_dir / 'play.log'})", file=stream)
    est, prof = outputs.estimate, outputs.profile
    if est is None or prof is None:
        print("no output from the node: see node.log", file=stream)
        return 1
    lo, hi = est.a_v_ci95
    line = (f"final track estimate (data time {est.stamp_s:.0f} s, {outputs.count} outputs): "
            f"A_v = {est.a_v_m_rad:.3e} m rad, 95 % [{lo:.3e}, {hi:.3e}]")
    print(line, file=stream)
    if true_a_v_m_rad is not None:
        inside = "inside" if lo <= true_a_v_m_rad <= hi else "OUTSIDE"
        print(f"recording's true A_v = {true_a_v_m_rad:.3e} m rad: {inside} the interval "
              f"({100 * (est.a_v_m_rad / true_a_v_m_rad - 1):+.1f} %)", file=stream)
    print(f"speed {est.speed_mps:.2f} m/s, {est.values.get('segments', float('nan')):.0f} "
          "segments", file=stream)
    print_profile(list(prof.positions_m), list(prof.comfort_index),
                  title="Comfort predicted by the live node (headline; ORE-fit column)",
                  stream=stream,
                  extra={"c_I ORE fit": list(prof.comfort_index_ore_fit)})
    print("=" * 78, file=stream)
    return 0


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ParameterError

    out_dir = Path(args.out) if args.out else Path("out/demo")
    code = 0
    if not args.no_live:
        if not args.rate > 0:
            raise ParameterError("--rate", args.rate, "must be > 0")
        bag = Path(args.bag) if args.bag else BUNDLED_BAG
        if not bag.exists():
            raise ParameterError("--bag", str(bag), "no such recording")
        true_a_v = args.true_a_v
        if true_a_v is None and not args.bag:
            true_a_v = BUNDLED_TRUE_A_V_M_RAD
        code = run_live_demo(bag, out_dir / "live", args.rate, true_a_v)
        print()
    model_code = run_model_demo(None if args.no_figures else out_dir)
    print()
    body_code = run_car_body_demo(out_dir / "car_body")
    return code or model_code or body_code


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="live node demo on the bundled recording, then the "
                       "paper's car and its figures",
                       description="Start the node, play the bundled recording to it over "
                       "localhost DDS with the monitor showing, summarise the estimate and "
                       "comfort; then print the predicted comfort profile of the paper's car "
                       "at 300 km/h on an ORE-mid track and write the paper's figures; then "
                       "replay a synthetic recording with car-body accelerometers of a car "
                       "unlike the configured one, with the configured and the identified "
                       "car, and print measured beside predicted comfort.")
    p.add_argument("--out", metavar="DIR", default="out/demo",
                   help="output directory (figures go to DIR/figures, logs to DIR/live, the "
                   "car-body runs to DIR/car_body; default out/demo)")
    p.add_argument("--bag", metavar="BAG", help="recording to play (default: the bundled "
                   "bags/ore_mid_300kmh)")
    p.add_argument("--true-a-v", type=float, metavar="X",
                   help="true A_v of the recording for the summary (m rad; known for the "
                   "bundled one)")
    p.add_argument("--rate", type=float, default=3.0,
                   help="playback rate of the live part (default 3)")
    p.add_argument("--no-live", action="store_true", help="skip the live node part")
    p.add_argument("--no-figures", action="store_true", help="do not write the figures")
    p.set_defaults(func=run)
