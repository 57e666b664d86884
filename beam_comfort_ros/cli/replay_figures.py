"""The figures of a replay, each drawn once, on two cores where the machine has them.

By default ``beam-comfort replay`` writes three PNG files (``comfort_heatmap.png``,
``a_v.png``, ``along_line.png``; ``validation.png`` too with car-body accelerometers) and
``report.html``, whose page holds four figures inline (profile, heat map, spectrum, A_v; the
car-body figure with car-body accelerometers). Drawing them with matplotlib cost about a
second and a half on this package's 2-core reference machine, more than reading and
replaying a 3-min recording (docs/bench_fast_start.md). Here:

* a figure the page shares with a file (the heat map always, A_v without ``--baseline``) is
  drawn once, and the page embeds the file's PNG bytes;
* with more than one process allowed, matplotlib is imported once, then a forked child
  (:class:`~.prefetch.ForkedProducer`) draws part of the figures while this process draws the
  rest (the split is by their measured cost, :data:`COSTS`);
* :class:`FigureServer` takes the import (0.4-0.5 s, a fifth of a 3-min replay) off the
  replay's path: forked when the replay starts, it imports matplotlib on the core the reading
  leaves idle, waits for the summary, then draws the figures as above
  (itself and one forked child), and the replay process never imports matplotlib.

The PNG bytes are the same either way: the same figure code, and matplotlib's Agg output does
not depend on the process that draws it (tested).
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .along_line_files import AlongLineSeries
    from .car_body_report import CarBodySeries

#: relative cost of drawing each figure (measured on a 3-min recording, in a process that has
#: drawn one figure before: ms / 100, rounded)
COSTS = {"comfort_heatmap.png": 2.1, "a_v.png": 1.6, "along_line.png": 1.6,
         "validation.png": 1.6, "fig-profile": 1.5, "fig-spectrum": 2.1, "fig-a-v": 1.6,
         "fig-heatmap": 2.1, "fig-car-body": 1.5}


@dataclass(frozen=True)
class FigureInputs:
    """What a replay's figures are drawn from, small and picklable (the figure server is
    sent it): the written summary.json (a dict), the outputs' series for ``along_line.png``
    and ``validation.png`` (None without outputs, or without car-body outputs), and the
    baseline run's summary.json (the page's profile and A_v show it)."""

    summary: dict[str, Any]
    along: AlongLineSeries | None = None
    car_body: CarBodySeries | None = None
    baseline: dict[str, Any] | None = None


@dataclass(frozen=True)
class FigureJob:
    """One figure to draw: ``key`` (a file name or a page figure's ``id``) and the function
    that draws it (PNG bytes, None when there is nothing to draw)."""

    key: str
    draw: Callable[[], bytes | None]


def plan(inputs: FigureInputs, *, files: bool, page: bool) -> list[FigureJob]:
    """The figures a replay draws from ``inputs``: the files' (``files``) and those of the
    page (``page``) that are not the same as a file's."""
    from . import along_line_files, car_body_report, report

    summary, along, car_body, baseline = (inputs.summary, inputs.along, inputs.car_body,
                                          inputs.baseline)

    def png(make: Callable[[], Any]) -> Callable[[], bytes | None]:
        def draw() -> bytes | None:
            fig = make()
            return None if fig is None else report._png(fig)
        return draw

    jobs = []
    if files and summary.get("timeline"):
        jobs += [FigureJob("comfort_heatmap.png", png(lambda: report.figure_heatmap(summary))),
                 FigureJob("a_v.png", png(lambda: report.figure_a_v(summary)))]
    if files and along is not None and along.km.size:
        jobs.append(FigureJob("along_line.png", lambda: along_line_files.along_line_png(
            along, report._subtitle(summary))))
    if files and car_body is not None:
        jobs.append(FigureJob("validation.png", lambda: car_body_report.validation_png(
            car_body, report._subtitle(summary))))
    if page and summary.get("timeline"):
        drawn = {j.key for j in jobs}
        jobs.append(FigureJob("fig-profile",
                              png(lambda: report.figure_profile(summary, baseline))))
        if report.SAME_AS_FILES["fig-heatmap"] not in drawn:
            jobs.append(FigureJob("fig-heatmap", png(lambda: report.figure_heatmap(summary))))
        jobs.append(FigureJob("fig-spectrum", png(lambda: report.figure_spectrum(summary))))
        if baseline is not None or report.SAME_AS_FILES["fig-a-v"] not in drawn:
            jobs.append(FigureJob("fig-a-v", png(lambda: report.figure_a_v(summary, baseline))))
    if page and (summary.get("final") or {}).get("comfort_index_measured"):
        jobs.append(FigureJob("fig-car-body", png(lambda: report.figure_car_body(summary))))
    return jobs


def split(jobs: Sequence[FigureJob]) -> tuple[list[FigureJob], list[FigureJob]]:
    """Two shares of about equal cost (:data:`COSTS`), the most costly figures placed first;
    each share keeps the jobs' order."""
    shares: tuple[list[int], list[int]] = ([], [])
    load = [0.0, 0.0]
    for i in sorted(range(len(jobs)), key=lambda i: -COSTS.get(jobs[i].key, 2.0)):
        k = 0 if load[0] <= load[1] else 1
        shares[k].append(i)
        load[k] += COSTS.get(jobs[i].key, 2.0)
    return ([jobs[i] for i in sorted(shares[0])], [jobs[i] for i in sorted(shares[1])])


def draw(jobs: Sequence[FigureJob], processes: int = 1) -> dict[str, bytes]:
    """Draw ``jobs``: ``{key: PNG bytes}`` (a job that drew nothing is left out).

    With ``processes=2`` (and forking safe, :func:`~.prefetch.can_fork`), a forked child
    draws one share (:func:`split`) while this process draws the other.
    """
    drawn: dict[str, bytes] = {}
    if processes > 1 and len(jobs) > 1:
        from . import report
        from .prefetch import ForkedProducer, can_fork

        if can_fork():
            report._pyplot()  # imported once, here: the child inherits it
            theirs, ours = split(jobs)
            stream = ForkedProducer(lambda: ((j.key, j.draw()) for j in theirs)).start()
            try:
                for job in ours:
                    _keep(drawn, job.key, job.draw())
                for key, data in stream:
                    _keep(drawn, key, data)
            finally:
                stream.close()
            return {j.key: drawn[j.key] for j in jobs if j.key in drawn}
    for job in jobs:
        _keep(drawn, job.key, job.draw())
    return drawn


class FigureServer:
    """A forked process that imports matplotlib while the replay runs and then draws the
    replay's figures (:func:`plan`, :func:`draw` on two processes) from the summary it is
    sent.

    :meth:`start` returns None where forking is not safe (:func:`~.prefetch.can_fork`). If
    the server fails (it died, or sent nothing), :meth:`draw` draws in this process, so a
    replay never loses its figures to it; what the figure code itself raises is raised here
    the same way.
    """

    def __init__(self, process: Any, conn: Any) -> None:
        self._process = process
        self._conn = conn
        self._asked = False

    @classmethod
    def start(cls) -> FigureServer | None:
        """Fork the server now (None where forking is not safe)."""
        from .prefetch import can_fork

        if not can_fork():
            return None
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        ours, theirs = ctx.Pipe(duplex=True)
        # not a daemon: it forks a child of its own; close() ends it
        process = ctx.Process(target=_serve, args=(theirs, ours), name="beam-comfort-figures")
        process.start()
        theirs.close()
        return cls(process, ours)

    @property
    def pid(self) -> int:
        """The server's process id."""
        return int(self._process.pid)

    def draw(self, inputs: FigureInputs, *, files: bool, page: bool) -> dict[str, bytes]:
        """The figures of :func:`plan` with these arguments, drawn by the server: ``{key: PNG
        bytes}`` as :func:`draw` returns them."""
        request = (inputs, files, page)
        self._asked = True
        try:
            self._conn.send(request)
            kind, payload = self._conn.recv()
        except (EOFError, OSError):
            kind, payload = "lost", None
        finally:
            self.close()
        if kind == "done":
            return dict(payload)
        # the server died or its drawing failed: draw here (a failure of the figure code
        # is raised by it here again, with this process's traceback)
        return draw(plan(inputs, files=files, page=page), 1)

    def close(self) -> None:
        """End the server: asked, it has sent its figures and is exiting; never asked (the
        replay failed or had nothing to draw), it has nothing to finish and is terminated."""
        self._conn.close()
        if self._asked:
            self._process.join(2.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2.0)


def _serve(conn: Any, parents: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an interrupt is the replay's to handle
    parents.close()
    try:
        from . import along_line_files, report  # noqa: F401 - imported before the request

        report._pyplot()
        try:
            inputs, files, page = conn.recv()
        except EOFError:  # the replay ended without figures
            return
        conn.send(("done", draw(plan(inputs, files=files, page=page), processes=2)))
    except BaseException as exc:  # noqa: BLE001 - reported, then drawn by the replay
        from .prefetch import send_error

        send_error(conn, exc)
    finally:
        conn.close()


def _keep(drawn: dict[str, bytes], key: str, data: bytes | None) -> None:
    if data is not None:
        drawn[key] = data


def page_figures(drawn: Mapping[str, bytes], baseline: bool) -> dict[str, bytes]:
    """The page's figures among ``drawn`` (by figure ``id``), the files' PNGs standing for
    the page's figures that are the same (:data:`~.report.SAME_AS_FILES`)."""
    from . import report

    page = {k: v for k, v in drawn.items() if k.startswith("fig-")}
    for ident, name in report.SAME_AS_FILES.items():
        if ident == "fig-a-v" and baseline:
            continue  # the page's A_v shows the baseline run as well
        if ident not in page and name in drawn:
            page[ident] = drawn[name]
    return page


def write_files(out: Path, drawn: Mapping[str, bytes],
                names: Sequence[str] = ("comfort_heatmap.png", "a_v.png", "validation.png"),
                ) -> None:
    """Write the drawn files among ``names`` into ``out``."""
    for name in names:
        if name in drawn:
            (out / name).write_bytes(drawn[name])
