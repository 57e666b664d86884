"""Benchmark of ``beam-comfort campaign`` against the same replays one after another.

16 short synthetic recordings (``beam-comfort synth``, 2 x 1 kHz, ``--seconds`` each) x 2
variants (``--grid car.length_m=20,24``), all without plots, timed as a user times them
(subprocess start to exit), in the same run:

* ``sequential``: the 32 ``beam-comfort replay BAG --set car.length_m=V --out DIR
  --no-plots`` calls one after another;
* ``local``: ``beam-comfort campaign DIR --grid ... --out OUT --no-plots`` on its default local
  cluster (one worker process per core; cluster start-up included);
* ``scheduler``: the same campaign with ``--scheduler`` on a ``dask scheduler`` with two
  ``dask worker`` processes (``--nthreads 1``) already running on 127.0.0.1.

Goals: local <= 0.6 x sequential; scheduler within 10 % of local. The campaign tables are
checked against each other (same figures). Results go to ``docs/bench_campaign.md``.

Usage: ``python bench/bench_campaign.py [--bags 16] [--seconds 60]``
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXE = str(Path(sys.executable).with_name("beam-comfort"))
DASK = str(Path(sys.executable).with_name("dask"))
VALUES = ("20", "24")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as for a pip-installed package
    env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.executable).parent.parent))
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def _run(cmd: list[str]) -> tuple[float, str]:
    """Wall time of a command and its standard error."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{cmd} failed ({proc.returncode}):\n{proc.stderr}")
    return wall, proc.stderr


def _timed(cmd: list[str]) -> float:
    return _run(cmd)[0]


def _ready_s(stderr: str) -> float:
    """The cluster start-up the campaign reports ("... (ready in X s)")."""
    for line in stderr.splitlines():
        if "(ready in " in line:
            return float(line.split("(ready in ")[1].split(" s)")[0])
    return float("nan")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_cluster(n_workers: int, logs: Path) -> tuple[str, list[subprocess.Popen]]:
    """``dask scheduler`` and ``n_workers`` ``dask worker`` processes, all on 127.0.0.1."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    local = "127.0.0.1:0"
    procs = []

    def start(name: str, cmd: list[str]) -> None:
        log = open(logs / f"{name}.log", "w")  # noqa: SIM115 - lives as long as the process
        procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env()))

    start("scheduler", [DASK, "scheduler", "--host", "127.0.0.1", "--port",
                        address.rsplit(":", 1)[1], "--no-dashboard", "--dashboard-address",
                        local, "--no-jupyter"])
    for i in range(n_workers):
        start(f"worker{i}", [DASK, "worker", address, "--host", "127.0.0.1", "--no-dashboard",
                             "--dashboard-address", local, "--nthreads", "1", "--nworkers",
                             "1", "--no-nanny"])
    from distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(n_workers, timeout=60)
    return address, procs


def stop_cluster(procs: list[subprocess.Popen]) -> None:
    for proc in reversed(procs):
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _figures(path: Path) -> dict[tuple[str, str], tuple[str, ...]]:
    with open(path, newline="") as fh:
        return {(Path(r["bag"]).name, r["variant"]): (r["status"], r["a_v_m_rad"],
                                                      r["comfort_index_max"])
                for r in csv.DictReader(fh)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bags", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--doc", default=str(ROOT / "docs" / "bench_campaign.md"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as tmp:
        root = Path(tmp)
        bags = root / "bags"
        bags.mkdir()
        for i in range(args.bags):
            subprocess.run([EXE, "synth", str(bags / f"run{i:02d}"), "--seconds",
                            str(args.seconds), "--rate-hz", "1000", "--seed", str(i)],
                           check=True, env=_env(), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
        paths = sorted(bags.iterdir())
        _timed([EXE, "replay", str(paths[0]), "--out", str(root / "warm"), "--no-plots"])
        grid = ["--grid", "car.length_m=" + ",".join(VALUES)]

        t0 = time.perf_counter()
        for bag in paths:
            for v in VALUES:
                _timed([EXE, "replay", str(bag), "--set", f"car.length_m={v}", "--out",
                        str(root / "seq" / bag.name / v), "--no-plots"])
        sequential = time.perf_counter() - t0
        print(f"sequential: {2 * len(paths)} replay calls in {sequential:.2f} s", flush=True)

        local, err = _run([EXE, "campaign", str(bags), *grid, "--out", str(root / "local"),
                           "--no-plots"])
        local_ready = _ready_s(err)
        print(f"local cluster: {local:.2f} s (cluster ready in {local_ready:.1f} s)",
              flush=True)

        logs = root / "logs"
        logs.mkdir()
        t0 = time.perf_counter()
        address, procs = start_cluster(2, logs)
        cluster_start = time.perf_counter() - t0
        try:
            remote = _timed([EXE, "campaign", str(bags), *grid, "--out",
                             str(root / "remote"), "--scheduler", address, "--no-plots"])
        finally:
            stop_cluster(procs)
        print(f"scheduler with two workers: {remote:.2f} s (cluster start {cluster_start:.2f} "
              "s, not included)", flush=True)
        a, b = _figures(root / "local" / "campaign.csv"), _figures(root / "remote" /
                                                                   "campaign.csv")
        assert a == b and len(a) == 2 * len(paths), "the two campaigns differ"
        assert all(v[0] == "ok" for v in a.values())

    ratio = local / sequential
    spread = remote / local - 1
    runs_local = local - local_ready  # the same campaign once its cluster is up
    spread_runs = remote / runs_local - 1
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    lines = [
        "# Campaign benchmark",
        "",
        f"Produced by `bench/bench_campaign.py` ({stamp}; {len(paths)} synthetic recordings of "
        f"{args.seconds:g} s, 2 x 1 kHz, x 2 variants `car.length_m=20,24` = {2 * len(paths)} "
        "runs, no plots; each figure is one run of the whole command as a user times it; "
        f"machine shared, {os.cpu_count()} cores).",
        "",
        "| how | wall s | x sequential | goal |",
        "|---|---|---|---|",
        f"| {2 * len(paths)} `beam-comfort replay` calls one after another | {sequential:.2f} | "
        "1.00 | |",
        f"| `beam-comfort campaign` on its local cluster ({os.cpu_count()} worker processes, "
        f"start-up included) | {local:.2f} | {ratio:.2f} | <= 0.6: "
        f"{'met' if ratio <= 0.6 else 'not met'} |",
        f"| `beam-comfort campaign --scheduler` on 2 `dask worker` processes (cluster already "
        f"running; it took {cluster_start:.1f} s to start) | {remote:.2f} | "
        f"{remote / sequential:.2f} | within 10 % of local: {spread:+.0%}, "
        f"{'met' if abs(spread) <= 0.10 else 'not met'} |",
        "",
        f"The local campaign's cluster was ready {local_ready:.1f} s after its start; without "
        f"that start-up it took {runs_local:.2f} s, and the `--scheduler` campaign "
        f"{spread_runs:+.0%} of that (the scheduler's own cluster was up before).",
        "",
        "The two campaign tables hold the same figures for every run (checked).",
        "",
    ]
    text = "\n".join(lines)
    Path(args.doc).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
