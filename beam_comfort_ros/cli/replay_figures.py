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

:func:`label_contours` labels a heat map's class-limit contours legibly (apart, near
horizontal), where matplotlib's ``clabel`` turns them upright on a ramp and stacks them
where two limits run close together.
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
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the replay's handler is the replay's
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


#: the most a contour label is turned from horizontal, degrees: up to 45 degrees a line of
#: text runs more across than up the page and is read without turning the head; a label of
#: a steeper contour is written across it, horizontally (:func:`label_contours`)
MAX_LABEL_TURN_DEG = 45.0


@dataclass(frozen=True)
class _Places:
    """Where a label of one piece of contour can go, before other labels are placed: the
    candidates' centres (display px, (n, 2)), the half width and height of their boxes
    (padded, px), the angle of the contour there (degrees, upright), the half length of the
    contour broken under the label (px), their cost (lower is better) and whether the label
    is written horizontally across the contour."""

    centre: Any
    half_w: Any
    half_h: Any
    angle: Any
    gap: Any
    cost: Any
    across: bool


def label_contours(cs: Any, fmt: Mapping[float, str], fontsize: float = 7.0, *,
                   spacing_px: float = 5.0) -> list[Any]:
    """Label the line contours ``cs`` (``fmt``: each level's text) legibly: no label's box
    overlaps another's or has another line through it, each lies inside the axes with its
    line going on at both sides, and none is turned more than :data:`MAX_LABEL_TURN_DEG`
    from horizontal.

    matplotlib's ``clabel`` puts a label on every piece of contour long enough, where the
    piece is straightest, and turns it with the piece: upright where the class limits run
    across the car (the speed changing, the start of a run), on top of one another where two
    limits run close together. Here every level gets one label first, the level with the
    fewest places for it first, where its contour runs within :data:`MAX_LABEL_TURN_DEG` of
    horizontal and straight under the label, clear of the labels placed and of the other
    lines, away from them and from the piece's ends where it can; a level without such a
    place is labelled horizontally across a steep stretch (its line broken under the text
    only); then each other piece, the longest first, gets one label where it has room. A
    level with no room for a label at all (a sliver, a corner) is left unnamed rather than
    covered. The labels are ``clabel``'s own (``manual`` positions, ``inline``, the
    contours' colours).

    Call it once the axes have their final size (after the colour bar): the placement is
    in display pixels. Returns the labels' texts.
    """
    import numpy as np
    from matplotlib.text import Text

    ax = cs.axes
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    pad = 1.5 * fig.dpi / 72.0  # clear space around a label's box, px
    stub = 6.0 * fig.dpi / 72.0  # the least of a line left visible at each side of its label
    step = 2.0  # px between the points the contours are resampled at
    frame = ax.bbox
    levels = [float(v) for v in cs.levels]
    sizes = {}
    for v in levels:
        text = fmt.get(v, f"{v:1.3f}")  # clabel's text for a level fmt does not name
        ext = Text(0, 0, text, figure=fig, fontsize=fontsize).get_window_extent(renderer)
        sizes[v] = (float(ext.width), float(ext.height))
    # every piece of contour at points `step` apart along it, in display pixels
    pieces: list[tuple[float, Any, Any]] = []  # (level, points (m, 2), their arc length)
    for v, segs in zip(levels, cs.allsegs, strict=True):
        for seg in segs:
            xy = ax.transData.transform(np.asarray(seg, dtype=float))
            xy = xy[np.all(np.isfinite(xy), axis=1)]
            arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
            if len(xy) < 2 or arc[-1] < 4 * step:
                continue
            at = np.arange(0.0, arc[-1] + 1e-9, step)
            pieces.append((v, np.column_stack([np.interp(at, arc, xy[:, 0]),
                                               np.interp(at, arc, xy[:, 1])]), at))
    if not pieces:
        return []
    cloud = np.concatenate([pts for _, pts, _ in pieces])
    owner = np.concatenate([np.full(len(pts), k) for k, (_, pts, _) in enumerate(pieces)])
    cloud_arc = np.concatenate([at for _, _, at in pieces])

    def candidates(k: int, across: bool) -> _Places | None:
        """The places of a label on piece ``k`` that no other label can take away."""
        v, pts, at = pieces[k]
        w, h = sizes[v]
        half = int(round(w / 2 / step))  # half a label's width, in points of the piece
        idx = np.arange(1 if across else half, len(pts) - (1 if across else half), 3)
        if idx.size == 0 or (np.allclose(pts[0], pts[-1]) and at[-1] < 2 * w):
            return None  # too short, or a small closed loop
        last = len(pts) - 1
        a, b, c = pts[np.clip(idx - half, 0, last)], pts[np.clip(idx + half, 0, last)], \
            pts[idx]
        d = b - a
        angle = (np.degrees(np.arctan2(d[:, 1], d[:, 0])) + 90.0) % 180.0 - 90.0
        # how far the piece strays from the label's chord under it
        window = pts[np.clip(idx[:, None] + np.arange(-half, half + 1)[None, :], 0,
                             last)] - a[:, None, :]
        bend = np.abs(d[:, None, 0] * window[..., 1] - d[:, None, 1] * window[..., 0]).max(
            axis=1) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        if across:  # horizontal, the contour broken where it runs under the text only
            turn = np.zeros(idx.size)
            steep = np.radians(np.abs(angle))
            gap = np.minimum(w / 2 / np.maximum(np.cos(steep), 1e-9),
                             h / 2 / np.maximum(np.sin(steep), 1e-9))
            ok = np.ones(idx.size, dtype=bool)
        else:
            turn = np.radians(angle)
            gap = np.full(idx.size, w / 2)
            ok = (np.abs(angle) <= MAX_LABEL_TURN_DEG - 1.0) & (bend <= h / 2)
        # the line goes on beyond the label at both sides; the label inside the axes
        ok &= np.minimum(at[idx], at[-1] - at[idx]) >= gap + spacing_px + stub
        cos, sin = np.cos(turn), np.sin(turn)
        hw = (w * np.abs(cos) + h * np.abs(sin)) / 2 + pad
        hh = (w * np.abs(sin) + h * np.abs(cos)) / 2 + pad
        ok &= (c[:, 0] - hw >= frame.x0) & (c[:, 0] + hw <= frame.x1) \
            & (c[:, 1] - hh >= frame.y0) & (c[:, 1] + hh <= frame.y1)
        # no other line (nor this one, beyond its break) through the label: the lines'
        # points near a run of candidates, tested in the frame of each label
        sel = np.flatnonzero(ok)
        crossed = np.zeros(sel.size, dtype=bool)
        reach = w / 2 + h + 2 * pad
        for run in range(0, sel.size, 16):
            part = sel[run:run + 16]
            lo, hi = c[part].min(axis=0) - reach, c[part].max(axis=0) + reach
            near = np.flatnonzero(np.all((cloud >= lo) & (cloud <= hi), axis=1))
            rel = cloud[near][None, :, :] - c[part, None, :]
            cs_, sn = cos[part, None], sin[part, None]
            inside = (np.abs(rel[..., 0] * cs_ + rel[..., 1] * sn) <= w / 2 + pad) \
                & (np.abs(rel[..., 1] * cs_ - rel[..., 0] * sn) <= h / 2 + pad)
            own = (owner[near][None, :] == k) & (
                np.abs(cloud_arc[near][None, :] - at[idx[part], None])
                <= gap[part, None] + spacing_px)
            crossed[run:run + 16] = (inside & ~own).any(axis=1)
        sel = sel[~crossed]
        if sel.size == 0:
            return None
        # straight, level, away from the piece's ends
        cost = bend[sel] / h + np.abs(angle[sel]) / 90.0 \
            + np.abs(2.0 * at[idx[sel]] / at[-1] - 1.0)
        return _Places(c[sel], hw[sel], hh[sel], angle[sel], gap[sel], cost, across)

    cache: dict[tuple[int, bool], _Places | None] = {}
    boxes: list[tuple[float, float, float, float]] = []  # the labels placed, padded
    chosen: list[tuple[int, _Places, int]] = []  # (piece, its places, the one taken)

    def free(k: int, across: bool) -> tuple[int, float, int] | None:
        """How many places piece ``k`` has left, the cost of the best and its index
        (among its candidates), away from the labels placed."""
        if (k, across) not in cache:
            cache[k, across] = candidates(k, across)
        where = cache[k, across]
        if where is None:
            return None
        c, hw, hh = where.centre, where.half_w, where.half_h
        ok = np.ones(len(c), dtype=bool)
        for x0, y0, x1, y1 in boxes:
            ok &= (c[:, 0] + hw < x0) | (c[:, 0] - hw > x1) | (c[:, 1] + hh < y0) \
                | (c[:, 1] - hh > y1)
        sel = np.flatnonzero(ok)
        if sel.size == 0:
            return None
        cost = where.cost[sel]
        if chosen:
            others = np.array([p.centre[j] for _, p, j in chosen])
            dist = np.hypot(*(c[sel, None, :] - others[None, :, :]).transpose(2, 0, 1))
            w = sizes[pieces[k][0]][0]
            cost = cost + 2.0 * np.clip(1.0 - dist.min(axis=1) / (2.0 * w), 0.0, None)
        j = int(np.argmin(cost))
        return sel.size, float(cost[j]), int(sel[j])

    def place(k: int, across: bool, j: int) -> None:
        where = cache[k, across]
        assert where is not None
        (x, y), hw, hh = where.centre[j], where.half_w[j], where.half_h[j]
        boxes.append((x - hw, y - hh, x + hw, y + hh))
        chosen.append((k, where, j))

    # one label a level, the level with the fewest places left first; then horizontal ones
    for across in (False, True):
        while True:
            named = {pieces[k][0] for k, _, _ in chosen}
            best: tuple[int, float, int, int] | None = None  # (places, cost, piece, index)
            for v in (v for v in levels if v not in named):
                found = [(f, k) for k in range(len(pieces)) if pieces[k][0] == v
                         for f in [free(k, across)] if f is not None]
                if found:
                    (_, cost, j), k = min(found, key=lambda f: f[0][1])
                    total = sum(f[0] for f, _ in found)
                    if best is None or (total, cost) < best[:2]:
                        best = (total, cost, k, j)
            if best is None:
                break
            place(best[2], across, best[3])
    # then every other piece, the longest first
    for k in sorted(range(len(pieces)), key=lambda k: -pieces[k][2][-1]):
        if all(k != kk for kk, _, _ in chosen):
            f = free(k, False)
            if f is not None:
                place(k, False, f[2])
    texts = []
    for k, where, j in chosen:
        v = pieces[k][0]
        x, y = ax.transData.inverted().transform(where.centre[j])
        label = cs.clabel([v], fmt=fmt, fontsize=fontsize, inline=True,
                          inline_spacing=float(where.gap[j]) + spacing_px - sizes[v][0] / 2,
                          manual=[(x, y)])[-1]
        if where.across:
            label.set_rotation(0.0)
        texts.append(label)
    return texts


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
