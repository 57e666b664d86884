"""``beam-comfort campaign INPUT... --out DIR``: many recordings x many car variants, on Dask.

Every bag found in the INPUTs (bag directories, ``.mcap`` and ``.db3`` files, or folders
searched for them) is replayed once for every combination of the ``--grid NAME=v1,v2,...``
values, with ``--params``/``--set`` for the rest and the input topics of
``--front-topic``/``--rear-topic``/``--speed-topic``. Each run is :func:`.replay.replay`, the
function ``beam-comfort replay`` calls, so a run's figures equal a single replay's. The runs go
to a Dask distributed cluster: by default a local one on this machine (one single-threaded
worker process per core, everything bound to 127.0.0.1, no dashboard), or an existing one with
``--scheduler tcp://HOST:PORT`` (``docs/campaign.md``).

Written to ``DIR``:

``runs/<bag>/<variant>/``
    the run's replay outputs (``summary.json``, ``comfort/``, plots) and ``run.json``, its row
    of the table and the inputs it ran on (size and ``mtime_ns`` of each of the bag's files,
    the run's flat settings, its input topics), written last: a run whose ``run.json`` says
    ``ok`` for the same inputs is done, and a second call with the same ``--out`` skips it; a
    run whose inputs changed is redone, as every run with ``--force``. A run that is redone
    starts from an empty folder. ``<bag>`` and ``<variant>`` are folder names unique per bag
    path and per variant (:func:`bag_labels`, :func:`folder_name`); the full assignments are
    in ``run.json`` and in the table's ``variant`` column.
``campaign.csv``, ``campaign.parquet``
    one row per run: ``bag, variant, status`` (``ok``/``failed``), ``error``, one column per
    grid parameter (its contract name), ``a_v_m_rad, speed_mps, comfort_index_max,
    sigma_d1_mm, distance_m, outputs``. Figures come from the run's ``summary.json`` ``final``
    (``comfort_index_max`` = the largest c_I along the car; ``sigma_d1_mm`` and
    ``distance_m`` are empty where the replay reports none: a failed run, or sigma where the
    band does not cover D1); ``outputs`` is the number of outputs of the run. Floats are
    written with Python's ``repr``, so they read back to the same double.
``campaign.png``
    the distribution of ``comfort_index_max`` per variant (box and points).

A bag that cannot be replayed fails alone: its rows say why, the others are done; the exit
code is 1 when any run failed, 0 when every run is ok, 2 for a usage error.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import BagError, BeamComfortError, ParameterError
from .replay import DEFAULT_FRONT_TOPIC, DEFAULT_REAR_TOPIC, DEFAULT_SPEED_TOPIC, check_topics

RESULT_COLUMNS = ("a_v_m_rad", "speed_mps", "comfort_index_max", "sigma_d1_mm", "distance_m",
                  "outputs")
#: the last column: what the replay noted about its recording (the summary's ``notes``, joined
#: by `` | ``): a run can be ``ok`` on a truncated bag or with segments dropped
NOTES_COLUMN = "notes"
RUN_FILE = "run.json"
#: how long to try to reach the scheduler of ``--scheduler``, s
CONNECT_TIMEOUT_S = 20.0
#: name of the variant when there is no ``--grid``
BASE_VARIANT = "base"
#: longest folder name (bytes of UTF-8) used as it is under ``runs/``; longer names are
#: shortened (:func:`folder_name`)
MAX_FOLDER_NAME = 120
#: bytes of a shortened folder name's readable prefix
SHORT_PREFIX = 80
#: hex digits of the hash that ends a shortened folder name
FOLDER_HASH = 12
#: characters never put in a variant's folder name: path separators, and those that Windows
#: and SMB shares refuse
UNSAFE_CHARS = frozenset('/\\:*?"<>|')
#: more variants than this: campaign.png's labels stand upright, each on one line
MANY_VARIANTS = 12
#: schemes of a ``--scheduler`` address (``tls`` for a cluster configured with TLS)
SCHEDULER_SCHEMES = ("tcp", "tls")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "campaign", help="replay many recordings x car variants on a Dask cluster",
        description="Replay every bag of the INPUTs once for every combination of the --grid "
        "values, on a local Dask cluster or an existing one (--scheduler). Writes "
        "DIR/campaign.csv, DIR/campaign.parquet, DIR/campaign.png and each run's files under "
        "DIR/runs/. Exit 1 when any run failed.")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="bag directory, .mcap or .db3 file, or folder searched for bags")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--grid", metavar="NAME=V1,V2,...", action="append", default=[],
                   help="values of one parameter to run every bag with (repeatable: every "
                   "combination)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   dest="assignments", help="override one parameter for every run "
                   "(repeatable)")
    p.add_argument("--params", metavar="FILE", help="ROS 2 params file (config/comfort.yaml)")
    p.add_argument("--front-topic", default=DEFAULT_FRONT_TOPIC, metavar="T",
                   help=f"front journal-box Imu topic of every bag (default "
                   f"{DEFAULT_FRONT_TOPIC})")
    p.add_argument("--rear-topic", default=DEFAULT_REAR_TOPIC, metavar="T",
                   help=f"rear journal-box Imu topic of every bag (default {DEFAULT_REAR_TOPIC})")
    p.add_argument("--speed-topic", default=DEFAULT_SPEED_TOPIC, metavar="T",
                   help=f"TwistStamped speed topic of every bag (default {DEFAULT_SPEED_TOPIC})")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler (tcp://HOST:PORT) instead of a local "
                   "cluster")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--force", action="store_true", help="redo runs already done")
    p.add_argument("--no-plots", action="store_true", help="skip each run's PNG plots")
    p.set_defaults(func=run)


# -- what to run ----------------------------------------------------------------------------
def split_values(text: str) -> list[str]:
    """``v1,v2,...`` split at the commas outside brackets (``[0,6.5],[0,13]`` is two).

    Raises
    ------
    ParameterError
        For brackets that do not pair up (``[1,20``, ``1],[2``).
    """
    out: list[str] = []
    current: list[str] = []
    depth = 0
    for ch in text:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(current).strip())
            current = []
        else:
            current.append(ch)
    out.append("".join(current).strip())
    if depth != 0 or any(v.count("[") + v.count("(") != v.count("]") + v.count(")")
                         for v in out):
        raise ParameterError("--grid", text, "unbalanced brackets")
    return out


def _digest(text: str, digits: int) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()[:digits]


def _utf8_len(text: str) -> int:
    return len(text.encode("utf-8", "surrogateescape"))


def folder_name(text: str, *, strict: bool = True) -> str:
    """``text`` as the name of a folder under ``runs/``.

    ``text`` itself when it is at most :data:`MAX_FOLDER_NAME` bytes long and safe; else a
    readable prefix of it (:data:`SHORT_PREFIX` bytes at most, unsafe characters replaced by
    ``_``), ``~`` and the first :data:`FOLDER_HASH` hex digits of the SHA-256 of ``text``: the
    same text always gives the same name, different texts different names.

    Parameters
    ----------
    text : str
        A variant's name (``NAME=VALUE,...``) or a bag's label.
    strict : bool
        Also refuse the characters of :data:`UNSAFE_CHARS`, control characters and a leading
        ``.`` (variants). Without it (a bag's label, made of its own file names) only a name
        that no file system takes (empty, ``.``, ``..``, with ``/`` or NUL) is shortened.

    Returns
    -------
    str
        The folder name.
    """
    def bad(ch: str) -> bool:
        return ch in "/\0" or (strict and (ch in UNSAFE_CHARS or not ch.isprintable()))

    safe = (text not in ("", ".", "..") and not any(bad(ch) for ch in text)
            and not (strict and text.startswith(".")))
    if safe and _utf8_len(text) <= MAX_FOLDER_NAME:
        return text
    prefix = ""
    for ch in "".join("_" if bad(ch) else ch for ch in text).lstrip("."):
        if _utf8_len(prefix + ch) > SHORT_PREFIX:
            break
        prefix += ch
    return f"{prefix}~{_digest(text, FOLDER_HASH)}"


@dataclass(frozen=True)
class Variant:
    """One combination of grid values: its name and its ``NAME=VALUE`` assignments."""

    name: str
    assignments: tuple[str, ...]
    #: grid parameter -> its value as the settings hold it
    values: tuple[tuple[str, Any], ...]

    @property
    def folder(self) -> str:
        """The name of the variant's folders (:func:`folder_name` of :attr:`name`)."""
        return folder_name(self.name)


def variants(grid: Sequence[str], base: Any) -> tuple[list[str], list[Variant]]:
    """The grid's parameter names and its variants (every combination, in the order given),
    checked against ``base`` settings (ParameterError names the offending value)."""
    from ..core.params import parse_assignment

    axes: list[tuple[str, list[str]]] = []
    for item in grid:
        name, text = parse_assignment(item, "--grid")
        if any(name == n for n, _ in axes):
            raise ParameterError("--grid", item, f"{name} is given twice")
        values = split_values(text)
        if not all(values):
            raise ParameterError("--grid", item, "expected NAME=V1,V2,... with no empty value")
        if len(set(values)) != len(values):
            raise ParameterError("--grid", item, "a value is given twice")
        # the same value written twice (10000 and 1e4, true and True): one variant, not two
        seen: dict[str, str] = {}
        for text in values:
            key = json.dumps(plain(base.replace({name: text}).to_flat()[name]))
            if key in seen:
                raise ParameterError("--grid", item, f"{seen[key]} and {text} are the same "
                                     "value")
            seen[key] = text
        axes.append((name, values))
    names = [n for n, _ in axes]
    if not axes:
        return names, [Variant(BASE_VARIANT, (), ())]
    out = []
    for combo in itertools.product(*(values for _, values in axes)):
        assignments = tuple(f"{n}={v}" for n, v in zip(names, combo, strict=True))
        settings = base.replace(dict(zip(names, combo, strict=True)))
        flat = settings.to_flat()
        out.append(Variant(",".join(assignments), assignments,
                           tuple((n, flat[n]) for n in names)))
    return names, out


def _is_bag(path: Path) -> bool:
    from ..bag.storage import is_bag

    return is_bag(path)


#: files that make a folder the output of a replay or of a campaign's run, not a recording
#: (its ``comfort/`` bag holds the outputs): a folder holding one is not searched for bags
OUTPUT_MARKERS = ("summary.json", "run.json", "campaign.csv")


def find_bags(inputs: Sequence[str], exclude: Path | None = None,
              outputs_skipped: list[Path] | None = None) -> list[Path]:
    """The bags of the INPUTs, each once, in the order given (a folder's: sorted by their path
    in it; a bag directory is not searched inside; ``exclude`` and what is under it are left
    out).

    Symbolic links are followed (a folder reached twice is walked once) and a bag reached by
    two paths is one bag, under the first path (a linked file keeps the link's name). A folder
    holding a replay's or a campaign's outputs (:data:`OUTPUT_MARKERS`) is not searched: its
    ``comfort/`` bags are results, not recordings (appended to ``outputs_skipped`` when
    given). A file given that is inside a bag directory also given is that bag's, and not a
    bag of its own.

    Raises
    ------
    BagError
        An INPUT that does not exist, is ``exclude`` itself, is a file that is not a bag, or
        is a folder without bags.
    """
    from ..bag.storage import looks_like_storage_file

    found: list[Path] = []
    excluded = exclude.resolve() if exclude is not None else None

    def skip(p: Path) -> bool:
        return excluded is not None and (p == excluded or excluded in p.parents)

    for text in inputs:
        path = Path(text)
        if not path.exists():
            raise BagError(f"{path}: no such file or directory")
        if excluded is not None and path.resolve() == excluded:
            raise BagError(f"{path}: this is the --out directory, not a folder of recordings")
        if path.is_file():
            if not looks_like_storage_file(path):
                raise BagError(f"{path}: not a bag (expected a bag directory with "
                               "metadata.yaml, or an .mcap or .db3 file, or their .zstd)")
            found.append(path.resolve())
            continue
        if (path / "metadata.yaml").is_file():
            found.append(path.resolve())
            continue
        seen: set[Path] = set()
        here_found: list[tuple[str, Path]] = []  # (path as walked, resolved)
        for root, dirs, files in os.walk(path, followlinks=True):
            here = Path(root).resolve()
            if skip(here) or here in seen:
                dirs[:] = []
                continue
            seen.add(here)
            if (here / "metadata.yaml").is_file():
                here_found.append((root, here))
                dirs[:] = []
                continue
            if any((here / m).is_file() for m in OUTPUT_MARKERS):
                if outputs_skipped is not None:
                    outputs_skipped.append(here)
                dirs[:] = []
                continue
            dirs.sort()  # a folder reached by two paths: the first in name order is walked
            # a bag file keeps its own name (a link's, not its target's: its label), found
            # once by its target
            here_found.extend((os.path.join(root, f), here / f)
                              for f in files if _is_bag(here / f))
        # sorted by path as walked: a folder's files and subfolders by name, together
        found.extend(p for _, p in sorted(here_found, key=lambda item: Path(item[0]).parts))
        if not here_found:
            raise BagError(f"{path}: no bag found (no folder with metadata.yaml, no .mcap or "
                           ".db3 file, nor their .zstd)")
    unique: dict[Path, Path] = {}  # by the file or folder it is, the first path to it
    for p in found:
        unique.setdefault(p.resolve(), p)
    return [p for key, p in unique.items() if not (p.is_file() and key.parent in unique)]


def _sharing(labels: Mapping[Path, str]) -> list[Path]:
    """The bags whose label another bag has too."""
    count: dict[str, int] = {}
    for label in labels.values():
        count[label] = count.get(label, 0) + 1
    return [p for p, label in labels.items() if count[label] > 1]


def bag_labels(bags: Sequence[Path]) -> dict[Path, str]:
    """A unique folder name per bag for ``runs/<bag>/``, the same for the same bags at every
    call.

    Its name without ``.mcap``/``.db3``; where two bags share it, for every bag, its path
    with ``__`` between the parts below the bags' common folder. Where that is still shared,
    what makes the bags distinct is added, to those that share it: first their suffix
    (``run7`` and ``run7.mcap``, ``x.mcap`` and ``x.db3``), then ``~`` and a hash of their
    absolute path (``a/x`` and ``a__x``). A label too long for a folder is shortened
    (:func:`folder_name`).

    Raises
    ------
    BagError
        Two bags that would still share a folder (a hash collision; never seen).
    """
    from ..bag.storage import plain_name

    def stem(p: Path) -> str:
        plain = Path(plain_name(p))
        return plain.stem if plain.suffix in (".mcap", ".db3") else p.name

    labels = {p: stem(p) for p in bags}
    if _sharing(labels):
        common = Path(os.path.commonpath([str(p.parent) for p in labels]))
        labels = {p: "__".join((*p.relative_to(common).parts[:-1], stem(p))) for p in labels}
    for p in _sharing(labels):
        if p.suffix in (".mcap", ".db3"):
            labels[p] += p.suffix
    for p in _sharing(labels):
        labels[p] += f"~{_digest(str(p), 8)}"
    labels = {p: folder_name(label, strict=False) for p, label in labels.items()}
    shared = _sharing(labels)
    if shared:
        raise BagError(f"{shared[0]} and {shared[1]}: cannot give them distinct folders "
                       f"(both {labels[shared[0]]!r})")
    return labels


def bag_files(bag: str | Path) -> list[list[Any]]:
    """What a run of ``bag`` is keyed on: ``[name, size, mtime_ns]`` of each file the bag is
    read from (a bag directory: its ``metadata.yaml`` if it has one and the storage files the
    reader takes, :func:`~.bag.storage.resolve_bag`, by path inside it, sorted; a bare file
    by its name). Other files in a bag directory (notes, an output folder put there) are not
    part of the bag.

    Raises
    ------
    BagError
        If a file of the bag cannot be examined, or the bag cannot be resolved.
    """
    from ..bag.storage import resolve_bag

    path = Path(bag)
    try:
        if path.is_dir():
            members = list(resolve_bag(path).files)
            if (path / "metadata.yaml").is_file():
                members.append(path / "metadata.yaml")
            files = sorted({f.relative_to(path).as_posix(): f for f in members}.items())
        else:
            files = [(path.name, path)]
        out: list[list[Any]] = []
        for name, f in files:
            st = f.stat()
            out.append([name, st.st_size, st.st_mtime_ns])
    except OSError as exc:
        raise BagError(f"{path}: cannot examine the bag's files: {exc}") from None
    return out


def check_scheduler_address(address: str) -> str:
    """``address`` if it is a scheduler address ``tcp://HOST:PORT`` (or ``tls://``): a
    non-empty host (an IPv6 one in brackets) and a port from 1 to 65535.

    Raises
    ------
    ParameterError
        Naming the address and what is wrong with it.
    """
    def fail(why: str) -> ParameterError:
        return ParameterError("--scheduler", address, f"{why}; expected tcp://HOST:PORT")

    scheme, sep, rest = address.partition("://")
    if not sep:
        raise fail("no scheme")
    if scheme not in SCHEDULER_SCHEMES:
        raise fail(f"unknown scheme {scheme!r} (only {' and '.join(SCHEDULER_SCHEMES)})")
    if not rest:
        raise fail("no HOST:PORT")
    host, colon, port = rest.rpartition(":")
    if not colon or not port:
        raise fail("no port")
    if not (port.isascii() and port.isdigit()) or not 1 <= int(port) <= 65535:
        raise fail(f"port {port!r} is not a number from 1 to 65535")
    name = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not name:
        raise fail("no host")
    if any(ch in "/@?#[]" or ch.isspace() for ch in name) or (":" in name and name == host):
        raise fail(f"host {host!r} is not a host name or address (IPv6 in brackets)")
    return address


@dataclass(frozen=True)
class RunSpec:
    """One run: a bag with a variant's settings, and where its files go."""

    bag: str
    bag_label: str
    variant: str
    assignments: tuple[str, ...]
    out_dir: str
    plots: bool
    front_topic: str = DEFAULT_FRONT_TOPIC
    rear_topic: str = DEFAULT_REAR_TOPIC
    speed_topic: str = DEFAULT_SPEED_TOPIC

    @property
    def key(self) -> str:
        return f"{self.bag_label}/{self.variant}"

    @property
    def topics(self) -> dict[str, str]:
        """The input topics, by the name of the :func:`.replay.replay` argument."""
        return topic_inputs(self.front_topic, self.rear_topic, self.speed_topic)


def topic_inputs(front_topic: str = DEFAULT_FRONT_TOPIC, rear_topic: str = DEFAULT_REAR_TOPIC,
                 speed_topic: str = DEFAULT_SPEED_TOPIC) -> dict[str, str]:
    """The input topics of a run as its inputs (:func:`run_inputs`) record them."""
    return {"front_topic": front_topic, "rear_topic": rear_topic, "speed_topic": speed_topic}


# -- one run (on a worker) ------------------------------------------------------------------
def _number(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def row_from_summary(summary: Mapping[str, Any], outputs: int) -> dict[str, Any]:
    """The result columns of a run from its ``summary.json`` (None where it has no value)."""
    final = summary.get("final") or {}
    ci = [c for c in (_number(v) for v in final.get("comfort_index") or []) if c is not None]
    return {"a_v_m_rad": _number(final.get("a_v_m_rad")),
            "speed_mps": _number(final.get("speed_mps")),
            "comfort_index_max": max(ci) if ci else None,
            "sigma_d1_mm": _number(final.get("sigma_d1_mm")),
            "distance_m": _number(final.get("distance_m")),
            "outputs": int(outputs),
            NOTES_COLUMN: " | ".join(str(n) for n in summary.get("notes") or [])}


def plain(value: Any) -> Any:
    """``value`` as it reads back from JSON (lists for tuples), to compare with ``run.json``."""
    return json.loads(json.dumps(value))


def run_inputs(bag: str | Path, settings: Any,
               topics: Mapping[str, str] | None = None) -> dict[str, Any]:
    """What a run depends on: its bag's files (:func:`bag_files`), its flat settings and its
    input topics (:func:`topic_inputs`; replay's defaults when None)."""
    return inputs_record(bag_files(bag), plain(settings.to_flat()),
                         topic_inputs() if topics is None else topics)


def inputs_record(files: list[list[Any]], flat_settings: dict[str, Any],
                  topics: Mapping[str, str]) -> dict[str, Any]:
    """A run's inputs as ``run.json`` records them (:func:`run_inputs`): its bag's files,
    its flat settings (already JSON-plain) and its input topics."""
    return {"bag_files": files, "settings": flat_settings, "topics": dict(topics)}


def empty_run_dir(out: Path) -> None:
    """Make the run folder ``out`` an empty folder (what an earlier run left is removed).

    Raises
    ------
    BagError
        If it cannot be emptied or made.
    """
    import shutil

    try:
        if out.is_symlink() or out.is_file():
            out.unlink()
        elif out.is_dir():
            shutil.rmtree(out)
        out.mkdir(parents=True)
    except OSError as exc:
        raise BagError(f"{out}: cannot empty the run folder: {exc}") from None


def failed_row(bag: str, variant: str, error: str) -> dict[str, Any]:
    """The row of a run that gave no result: ``error`` says why, the result columns empty."""
    row: dict[str, Any] = {"bag": bag, "variant": variant, "status": "failed", "error": error}
    return {**row, **dict.fromkeys(RESULT_COLUMNS)}


def run_one(spec: RunSpec, params: str | None, assignments: Sequence[str]) -> dict[str, Any]:
    """Replay one bag with one variant (what a worker runs) in its emptied run folder; returns
    the run's row and writes it to ``run.json`` with the inputs the run depended on
    (:func:`run_inputs`, taken before the bag is read). Never raises for a bad bag: the row
    says why."""
    from .replay import load_settings, replay

    t0 = time.perf_counter()
    out = Path(spec.out_dir)
    row: dict[str, Any] = {"bag": spec.bag, "variant": spec.variant}
    inputs: dict[str, Any] | None = None
    try:
        empty_run_dir(out)
        settings = load_settings(params, [*assignments, *spec.assignments])
        inputs = run_inputs(spec.bag, settings, spec.topics)
        result = replay(spec.bag, out, settings, front_topic=spec.front_topic,
                        rear_topic=spec.rear_topic, speed_topic=spec.speed_topic,
                        plots=spec.plots, jobs=1)
        row.update(status="ok", error="")
        row.update(row_from_summary(result.summary, result.outputs))
        if result.outputs == 0:
            row.update(status="failed", error=f"{spec.bag}: no output could be computed "
                       "(see summary.json notes)")
    except BeamComfortError as exc:
        row.update(status="failed", error=str(exc))
    except Exception as exc:  # noqa: BLE001 - any crash of one run is that run's failure
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    for column in RESULT_COLUMNS:
        row.setdefault(column, None)
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = _worker_address()
    try:
        out.mkdir(parents=True, exist_ok=True)
        tmp = out / f".{RUN_FILE}.{os.getpid()}"
        tmp.write_text(json.dumps({"row": row, "inputs": inputs,
                                   "assignments": list(assignments), "params": params,
                                   "variant": list(spec.assignments), "plots": spec.plots},
                                  indent=1, allow_nan=False) + "\n")
        tmp.replace(out / RUN_FILE)
    except (OSError, ValueError) as exc:
        row.update(status="failed", error=f"{out}: cannot write {RUN_FILE}: {exc}")
    return row


def _worker_address() -> str:
    """The address of the Dask worker running this (empty outside a worker)."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return ""


def previous_run(spec: RunSpec, inputs: Mapping[str, Any] | None
                 ) -> tuple[str, dict[str, Any] | None]:
    """What the run folder holds of an earlier run of ``spec``: ``("done", row)`` for a run
    that is ok (its ``run.json``) with the same bag and the same ``inputs``
    (:func:`run_inputs`), ``("changed", None)`` for one that is ok with the same bag but other
    inputs (or none recorded), ``("new", None)`` for anything else (no run, a failed or
    interrupted one, another bag's). Recorded inputs without ``topics`` (a run of a version
    that had no topic options) are those of replay's default topics. A run made with
    ``--no-plots`` is redone ("changed") when plots are wanted; one with plots serves a call
    without them."""
    try:
        doc = json.loads((Path(spec.out_dir) / RUN_FILE).read_text())
    except (OSError, ValueError):
        return "new", None
    row = doc.get("row") if isinstance(doc, dict) else None
    if not isinstance(row, dict) or row.get("status") != "ok" or row.get("bag") != spec.bag:
        return "new", None
    recorded = doc.get("inputs")
    if isinstance(recorded, dict) and "topics" not in recorded:
        recorded = {**recorded, "topics": topic_inputs()}
    if inputs is None or recorded != plain(inputs):
        return "changed", None
    if spec.plots and doc.get("plots") is False:  # its PNGs are wanted now
        return "changed", None
    return "done", row


# -- the cluster ----------------------------------------------------------------------------
#: modules the local cluster's worker processes have imported before their first run (the first
#: makes them ignore Ctrl-C, which the campaign process handles)
WORKER_PRELOAD = ("beam_comfort_ros.cli.campaign_worker_init", "distributed", "numpy", "yaml",
                  "zstandard", "mcap.reader", "mcap.writer",
                  "beam_comfort_ros.cli.replay", "beam_comfort_ros.core.pipeline",
                  "beam_comfort_ros.core.model", "beam_comfort_ros.bag.reader",
                  "beam_comfort_ros.bag.writer", "beam_comfort_ros.bag.cdr",
                  "beam_comfort_ros.ros.conversions")


def _forkserver_workers() -> None:
    """Start the local cluster's workers from a fork server that has imported Dask, numpy and
    the replay modules once (:data:`WORKER_PRELOAD`), instead of spawning interpreters that
    each import them again (Dask's default): on a 2-core machine that start-up is most of a
    short campaign's overhead. The fork server is a fresh single-threaded process, so forking
    from it is safe."""
    import multiprocessing

    import dask

    dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
    from distributed.utils import get_mp_context

    get_mp_context()  # Dask's own preload list, replaced by ours (which includes it)
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(WORKER_PRELOAD))
    _start_forkserver()


def _start_forkserver() -> None:
    """Start the fork server (if it is not running) without the current directory on its
    ``sys.path``.

    The fork server is a ``python -c`` process, which puts the current directory first on
    ``sys.path``, and it imports :data:`WORKER_PRELOAD` before the workers it forks take the
    ``sys.path`` of this process: a file of the current directory named like a module
    (``html.py``, ``signal.py``) would be imported instead of it and stop every worker from
    starting. ``PYTHONSAFEPATH=1`` (Python 3.11) keeps the current directory off the fork
    server's ``sys.path``; the environment of this process is left as it was."""
    from multiprocessing import forkserver

    saved = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    try:
        forkserver.ensure_running()
    finally:
        if saved is None:
            del os.environ["PYTHONSAFEPATH"]
        else:
            os.environ["PYTHONSAFEPATH"] = saved


class Cluster:
    """A Dask client on ``scheduler`` or on a local cluster made for the campaign: one
    single-threaded worker process per core (or ``workers``), scheduler, workers and nannies
    listening on 127.0.0.1 only, no dashboard."""

    def __init__(self, scheduler: str | None, workers: int | None) -> None:
        import logging

        from distributed import Client, LocalCluster

        self.cluster = None
        try:
            if scheduler:
                self.client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            else:
                n = workers if workers else (os.cpu_count() or 1)
                _forkserver_workers()
                # the scheduler's HTTP server (health, metrics) runs even without the
                # dashboard: on a free port of 127.0.0.1 too
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            host="127.0.0.1",
                                            dashboard_address="127.0.0.1:0",
                                            silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
        except OSError as exc:
            self.close()
            raise BagError(f"cannot connect to the Dask scheduler {scheduler}: {exc}") from None
        except Exception:
            self.close()
            raise

    @property
    def description(self) -> str:
        workers = self.client.scheduler_info(n_workers=-1).get("workers", {})
        where = "local cluster" if self.cluster is not None else \
            f"scheduler {self.client.scheduler.address}"
        return f"{where}, {len(workers)} workers"

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
        if self.cluster is not None:
            self.cluster.close()


# -- progress -------------------------------------------------------------------------------
class RunProgress:
    """Runs done / total with the elapsed time and an ETA: a bar redrawn in place on a TTY, a
    line per finished run otherwise."""

    def __init__(self, total: int, stream: Any = None) -> None:
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = 0
        self.failed = 0
        self._closed = False
        self._start = time.monotonic()

    def start(self) -> None:
        """Count the elapsed time and the ETA from now (when the cluster is ready); on a TTY,
        draw the bar at 0 runs done."""
        self._start = time.monotonic()
        if self.tty:
            self._draw()

    def _draw(self) -> None:
        width = 30
        frac = self.done / max(self.total, 1)
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        elapsed = time.monotonic() - self._start
        self.stream.write(f"\rcampaign [{bar}] {self.done}/{self.total} runs, "
                          f"{self.failed} failed, {elapsed:.0f} s, {self._eta()}\x1b[K")
        self.stream.flush()

    def _eta(self) -> str:
        elapsed = time.monotonic() - self._start
        if self.done == 0:
            return "ETA -"
        return f"ETA {elapsed / self.done * (self.total - self.done):.0f} s"

    def update(self, row: Mapping[str, Any], worker: str = "") -> None:
        self.done += 1
        self.failed += row.get("status") != "ok"
        if self.tty:
            self._draw()
            return
        elapsed = time.monotonic() - self._start
        where = f" on {worker}" if worker else ""
        why = f": {row.get('error')}" if row.get("status") != "ok" else ""
        self.stream.write(f"run {self.done}/{self.total} {row.get('status')} "
                          f"{row.get('bag')} {row.get('variant')}{where} "
                          f"({elapsed:.1f} s, {self._eta()}){why}\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line (once)."""
        if self.tty and not self._closed:
            self.stream.write("\n")
            self.stream.flush()
        self._closed = True


# -- outputs --------------------------------------------------------------------------------
def table_columns(grid_names: Sequence[str]) -> list[str]:
    return ["bag", "variant", "status", "error", *grid_names, *RESULT_COLUMNS, NOTES_COLUMN]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):  # as the variant's name and a params file write it
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple):
        return json.dumps(list(value))
    return str(value)


def write_tables(out: Path, rows: Sequence[Mapping[str, Any]], grid_names: Sequence[str]
                 ) -> None:
    """``campaign.csv`` and ``campaign.parquet``, each written whole to a temporary file
    first."""
    import pyarrow as pa  # type: ignore[import-untyped]
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    columns = table_columns(grid_names)
    tmp_csv = out / f".campaign.csv.{os.getpid()}"
    with open(tmp_csv, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
    types = {"bag": pa.string(), "variant": pa.string(), "status": pa.string(),
             "error": pa.string(), "outputs": pa.int64(), NOTES_COLUMN: pa.string()}
    fields = []
    for c in columns:
        if c in types:
            fields.append(pa.field(c, types[c]))
        elif c in RESULT_COLUMNS:
            fields.append(pa.field(c, pa.float64()))
        else:  # a grid parameter: its values' own type
            sample = next((r.get(c) for r in rows if r.get(c) is not None), None)
            if isinstance(sample, bool):
                fields.append(pa.field(c, pa.bool_()))
            elif isinstance(sample, int):  # an integer parameter (structure.flexible_modes)
                fields.append(pa.field(c, pa.int64()))
            elif isinstance(sample, float):
                fields.append(pa.field(c, pa.float64()))
            elif isinstance(sample, list | tuple):
                fields.append(pa.field(c, pa.list_(pa.float64())))
            else:
                fields.append(pa.field(c, pa.string()))
    schema = pa.schema(fields)
    data = {}
    for f in schema:
        values = [row.get(f.name) for row in rows]
        if pa.types.is_string(f.type):
            values = [None if v is None else str(v) for v in values]
        elif pa.types.is_float64(f.type):
            values = [None if v is None else float(v) for v in values]
        data[f.name] = values
    tmp_parquet = out / f".campaign.parquet.{os.getpid()}"
    pq.write_table(pa.Table.from_pydict(data, schema=schema), tmp_parquet)
    # both complete before either replaces the last call's (a failure leaves those whole)
    tmp_csv.replace(out / "campaign.csv")
    tmp_parquet.replace(out / "campaign.parquet")


def _tick_text(value: str, width: int = 24) -> str:
    """A grid value as a tick label: itself, or its start and end around an ellipsis when it
    is longer than ``width`` characters (a long array)."""
    if len(value) <= width:
        return value
    tail = width // 3
    return f"{value[:width - tail - 1]}\u2026{value[-tail:]}"


def write_plot(out: Path, rows: Sequence[Mapping[str, Any]], variant_list: Sequence[Variant],
               grid_names: Sequence[str] = ()) -> None:
    """``campaign.png``: ``comfort_index_max`` per variant, box plot with the runs as points;
    each variant labelled by its grid values (the parameters' names on the axis) and with
    its runs that succeeded out of all."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [v.name for v in variant_list]
    data = [[float(r["comfort_index_max"]) for r in rows
             if r.get("variant") == v and r.get("status") == "ok"
             and r.get("comfort_index_max") is not None] for v in names]
    runs = [sum(r.get("variant") == v for r in rows) for v in names]
    many = len(names) > MANY_VARIANTS  # labels turned upright, on one line each
    width = min(max(6.0, 0.4 * len(names) + 2), 24.0) if many else max(6.0,
                                                                     1.1 * len(names) + 2)
    fig, ax = plt.subplots(figsize=(width, 6.4 if many else 4.8))
    positions = np.arange(1, len(names) + 1)
    kept = [(p, d) for p, d in zip(positions, data, strict=True) if d]
    if kept:
        ax.boxplot([d for _, d in kept], positions=[p for p, _ in kept], widths=0.5,
                   showfliers=False)
    rng = np.random.default_rng(0)
    for p, d in kept:
        ax.plot(p + rng.uniform(-0.12, 0.12, len(d)), d, "o", ms=4, alpha=0.6, color="C0")
    # counts above the boxes, in the axes' top strip
    for p, d, n in zip(positions, data, runs, strict=True):
        ax.text(float(p), 0.98, f"{len(d)}/{n} ok" if d else f"0/{n} ok:\nno result",
                transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=7,
                color="0.2" if d else "C3", rotation=90 if many else 0)
    values = [d for d in data if d]
    if values:
        lo = min(min(d) for d in values)
        hi = max(max(d) for d in values)
        pad = max(0.05 * (hi - lo), 0.05 * max(abs(hi), 1e-3))
        ax.set_ylim(lo - pad, hi + 4 * pad)  # headroom for the counts
    ax.set_xticks(positions)
    sep = " / " if many else "\n"
    ax.set_xticklabels([sep.join(_tick_text(a.split("=", 1)[1]) for a in v.assignments)
                        or v.name for v in variant_list], fontsize=8,
                       rotation=90 if many else 0)
    ax.set_xlim(0.4, len(names) + 0.6)
    ax.set_xlabel("\n".join(textwrap.wrap(" / ".join(grid_names), 90)) if grid_names
                  else "variant")
    ax.set_ylabel("max comfort index c_I along the car [m/s²]")
    n_bags = len({r.get("bag") for r in rows})
    ok = sum(len(d) for d in data)
    ax.set_title(f"Comfort index per variant ({n_bags} recording{'s' * (n_bags != 1)}; {ok} "
                 f"of {len(rows)} run{'s' * (len(rows) != 1)} with a result)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "campaign.png", dpi=110)
    plt.close(fig)


# -- the command ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignResult:
    rows: list[dict[str, Any]]
    skipped: int
    ran: int
    wall_s: float
    #: runs done before that were redone because their inputs changed
    redone: int = 0

    @property
    def failed(self) -> int:
        return sum(r.get("status") != "ok" for r in self.rows)


def campaign(inputs: Sequence[str], out_dir: str | Path, *, grid: Sequence[str] = (),
             assignments: Sequence[str] = (), params: str | None = None,
             scheduler: str | None = None, workers: int | None = None, force: bool = False,
             plots: bool = True, progress: RunProgress | None = None,
             stream: Any = None, front_topic: str = DEFAULT_FRONT_TOPIC,
             rear_topic: str = DEFAULT_REAR_TOPIC,
             speed_topic: str = DEFAULT_SPEED_TOPIC) -> CampaignResult:
    """Run the campaign and write its outputs (see the module docstring).

    ``front_topic``, ``rear_topic`` and ``speed_topic`` are the input topics of every bag,
    as :func:`.replay.replay` takes them.

    Raises
    ------
    ParameterError
        For a bad ``--grid``/``--set``/``--workers``/``--scheduler`` value, or input topics
        that are not three different ones (before anything runs).
    BagError
        An INPUT that does not exist or holds no bag, an output folder that cannot be
        written, a scheduler that cannot be reached.
    """
    from .replay import load_settings

    t0 = time.perf_counter()
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise ParameterError("--workers", workers, "must be a positive number of processes")
    if workers is not None and scheduler:
        raise ParameterError("--workers", workers, "applies to the local cluster only; the "
                             "cluster of --scheduler has its own workers")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    check_topics(front_topic, rear_topic, speed_topic)
    topics = topic_inputs(front_topic, rear_topic, speed_topic)
    base = load_settings(params, list(assignments))
    grid_names, variant_list = variants(grid, base)
    set_names = {a.partition("=")[0].strip() for a in assignments}
    for item, name in zip(grid, grid_names, strict=True):
        if name in set_names:
            raise ParameterError("--grid", item, f"{name} is also given with --set; give it "
                                 "in one of them")
    out = Path(out_dir).resolve()
    if out.exists() and not out.is_dir():
        raise ParameterError("--out", str(out_dir), "is a file, not a directory")
    stream = stream if stream is not None else sys.stderr
    outputs_skipped: list[Path] = []
    found = find_bags(inputs, exclude=out, outputs_skipped=outputs_skipped)
    if outputs_skipped:
        print(f"campaign: {len(outputs_skipped)} folders of earlier results left out (they "
              f"hold {' or '.join(OUTPUT_MARKERS)}), e.g. {outputs_skipped[0]}", file=stream,
              flush=True)
    bags = [b for b in found if _utf8_name(b)]
    unnamable = {b: _unnamable_rows(b, variant_list) for b in found if not _utf8_name(b)}
    labels = bag_labels(bags)
    params_path = str(Path(params).resolve()) if params else None
    specs = [RunSpec(str(bag), labels[bag], v.name, v.assignments,
                     str(out / "runs" / labels[bag] / v.folder), plots, front_topic,
                     rear_topic, speed_topic)
             for bag in bags for v in variant_list]
    grid_values = {v.name: dict(v.values) for v in variant_list}
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagError(f"{out}: cannot create output directory: {exc}") from None

    rows: dict[str, dict[str, Any]] = {}
    todo = []
    changed = 0
    expected = {} if force else _expected_inputs(bags, variant_list, params_path, assignments,
                                                 topics)
    for spec in specs:
        state, row = "new", None
        if not force:
            state, row = previous_run(spec, expected[spec.bag, spec.variant])
        if row is not None:
            rows[spec.key] = row
        else:
            todo.append(spec)
            changed += state == "changed"
    why = f" ({changed} of them because their inputs changed)" if changed else ""
    print(f"campaign: {len(found)} bags x {len(variant_list)} variants = "
          f"{len(found) * len(variant_list)} runs; {len(rows)} already done, {len(todo)} to "
          f"run{why}", file=stream, flush=True)
    if todo:
        progress = progress if progress is not None else RunProgress(len(todo), stream)
        t_cluster = time.perf_counter()
        cluster = Cluster(scheduler, workers)
        try:
            print(f"campaign: on {cluster.description} (ready in "
                  f"{time.perf_counter() - t_cluster:.1f} s)", file=stream, flush=True)
            progress.start()  # the ETA counts the runs' time, not the cluster's start
            rows.update(_run_all(cluster.client, todo, params_path, list(assignments),
                                 progress))
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (main.Terminated)
            import logging

            # a wait of Dask's client cut by the interrupt leaves a callback that fails as the
            # cluster closes (distributed.utils.sync: "cannot access free variable 'future'"),
            # logged with its traceback through tornado: nothing the user can act on
            logging.getLogger("tornado.application").setLevel(logging.CRITICAL)
            progress.close()
            from .main import Terminated

            how = "ended by SIGTERM" if isinstance(exc, Terminated) else "interrupted"
            print(f"campaign: {how} after {progress.done} of {len(todo)} runs; the finished "
                  f"ones are kept under {out / 'runs'}: the same command again runs the rest "
                  f"(tables and plot are written when every run is done)", file=stream,
                  flush=True)
            raise
        finally:
            progress.close()
            cluster.close()
    by_bag: dict[str, list[RunSpec]] = {}
    for spec in specs:
        by_bag.setdefault(spec.bag, []).append(spec)
    ordered = []
    for bag in found:
        for row in (unnamable[bag] if bag in unnamable else
                    [rows[spec.key] for spec in by_bag[str(bag)]]):
            row = dict(row)
            row.update(grid_values[row["variant"]])
            ordered.append(row)
    write_tables(out, ordered, grid_names)
    write_plot(out, ordered, variant_list, grid_names)
    return CampaignResult(ordered, skipped=len(specs) - len(todo), ran=len(todo),
                          wall_s=time.perf_counter() - t0, redone=changed)


def _utf8_name(path: Path) -> bool:
    """Whether ``path`` is valid UTF-8 (a name that is not cannot go to Dask's workers nor
    into the tables)."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _unnamable_rows(bag: Path, variant_list: Sequence[Variant]) -> list[dict[str, Any]]:
    """The failed rows of a bag whose path is not valid UTF-8 (not run)."""
    shown = os.fsencode(bag).decode("utf-8", "backslashreplace")
    why = (f"{shown}: the path is not valid UTF-8 (shown with \\x escapes): rename it to "
           "replay it in a campaign")
    return [failed_row(shown, v.name, why) for v in variant_list]


def _expected_inputs(bags: Sequence[Path], variant_list: Sequence[Variant],
                     params: str | None, assignments: Sequence[str],
                     topics: Mapping[str, str]
                     ) -> dict[tuple[str, str], dict[str, Any] | None]:
    """The inputs (:func:`run_inputs`) of each run, by ``(bag, variant name)``, as they are
    now; None for a bag whose files cannot be examined (its run says why)."""
    from .replay import load_settings

    settings = {v.name: plain(load_settings(params, [*assignments, *v.assignments]).to_flat())
                for v in variant_list}
    out: dict[tuple[str, str], dict[str, Any] | None] = {}
    for bag in bags:
        try:
            files: list[list[Any]] | None = bag_files(bag)
        except BagError:
            files = None
        for v in variant_list:
            out[str(bag), v.name] = None if files is None else \
                inputs_record(files, settings[v.name], topics)
    return out


def _run_all(client: Any, todo: Sequence[RunSpec], params: str | None,
             assignments: list[str], progress: RunProgress) -> dict[str, dict[str, Any]]:
    """Submit every run and collect the rows as they finish. A run whose worker dies is
    redone elsewhere by the scheduler; one that kills every worker it is given (Dask's
    ``allowed-failures``) fails with that reason."""
    from distributed import as_completed

    futures = {}
    for spec in todo:
        future = client.submit(run_one, spec, params, assignments, pure=False,
                               key=f"campaign-run-{spec.key}-{time.time_ns()}")
        futures[future] = spec
    rows: dict[str, dict[str, Any]] = {}
    for future in as_completed(futures):
        spec = futures[future]
        worker = ""
        try:
            row = future.result()
            worker = str(row.pop("worker", ""))
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the run's own failure
            row = failed_row(spec.bag, spec.variant, f"{type(exc).__name__}: {exc}")
        rows[spec.key] = row
        progress.update(row, worker)
        future.release()
    return rows


def run(args: argparse.Namespace) -> int:
    result = campaign(args.inputs, args.out, grid=args.grid, assignments=args.assignments,
                      params=args.params, scheduler=args.scheduler, workers=args.workers,
                      force=args.force, plots=not args.no_plots,
                      front_topic=args.front_topic, rear_topic=args.rear_topic,
                      speed_topic=args.speed_topic)
    ok = len(result.rows) - result.failed
    print(f"campaign: {ok} ok, {result.failed} failed, {result.skipped} skipped (done before), "
          f"{result.redone} redone (inputs changed) of {len(result.rows)} runs in "
          f"{result.wall_s:.1f} s -> {args.out}/campaign.csv", file=sys.stderr)
    for row in result.rows:
        if row.get("status") != "ok":
            print(f"beam-comfort campaign: failed: {row.get('bag')} {row.get('variant')}: "
                  f"{row.get('error')}", file=sys.stderr)
    return 1 if result.failed else 0


def read_table(path: str | Path) -> list[dict[str, str]]:
    """The rows of a ``campaign.csv`` as dictionaries of strings."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def rows_by_run(rows: Iterable[Mapping[str, Any]]) -> dict[tuple[str, str], Mapping[str, Any]]:
    """Rows keyed by ``(bag, variant)``."""
    return {(str(r["bag"]), str(r["variant"])): r for r in rows}
