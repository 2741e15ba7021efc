"""A plan's figure drawn beside the planning: the figure's data as plain arrays (:func:`plan_figure`, no
matplotlib) and a forked process (:class:`Drawing`) that imports matplotlib while the command plans, then
draws the data it is sent (pathgraph/faces/plotting.py, ``draw_plan``; a small figure drawn first pays
matplotlib's first-drawing costs meanwhile).

``pathgraph plan --plot`` otherwise pays matplotlib's import (~0.5 s) and the drawing (~0.3 s) after its plan,
about a third of the command's wall time for the README's crate query; in a child process on another core
they overlap the library's open and the query. Where ``os.fork`` is missing or fails, the figure is drawn
in this process, as before.
"""

from __future__ import annotations

import os
import pickle
import signal

import numpy as np

from pathgraph.errors import PathgraphError

__all__ = ["plan_figure", "torque_fraction", "Drawing"]


def torque_fraction(robot, tau: np.ndarray) -> np.ndarray:
    """τ as a signed fraction of its bounds: (τ - mid) / half-width of [lower, upper], ±1 at the bounds
    (τ / τmax for symmetric bounds)."""
    lower, upper = robot.torque_bounds
    if robot.torque_symmetric:
        return tau / upper
    return (tau - 0.5 * (lower + upper)) / (0.5 * (upper - lower))


def plan_figure(plan, robot) -> dict:
    """What a plan's figure shows, as plain values (picklable, no matplotlib): per piece its reach-avoid band
    and chosen profile from the piece's start (``s``, ``lower``, ``upper``, ``profile_s``, ``profile_sd``,
    ``length``, ``t0``), and the trajectory's ``t``, ``q``, q̇ and τ as fractions of their limits. A
    ValueError for a plan without motion."""
    if plan.trajectory is None or not plan.pieces:
        raise ValueError(f"the plan has no motion to plot: {plan.reason or 'goal equals start'}")
    pieces = []
    for p in plan.pieces:
        ras = p.profile.ras
        m = (ras.s >= p.s0 - 1e-12) & ras.mask
        pieces.append(
            {
                "s": ras.s[m] - p.s0,
                "lower": ras.lower[m],
                "upper": ras.upper[m],
                "profile_s": p.profile.s - p.s0,
                "profile_sd": p.profile.sd,
                "length": p.s1 - p.s0,
                "t0": p.t0,
            }
        )
    tr = plan.trajectory
    return {
        "method": plan.method,
        "duration": float(plan.duration),
        "pieces": pieces,
        "t": tr.t,
        "q": tr.q,
        "dq": tr.dq / robot.velocity_limit,
        "tau": torque_fraction(robot, tr.tau),
        "joint_names": list(robot.joint_names),
    }


class Drawing:
    """A child process, forked now, that imports matplotlib and waits for a figure to draw to ``out``:
    :meth:`send` gives it :func:`plan_figure`'s data, :meth:`wait` returns once the file is written (a
    PathgraphError saying why where it could not be), :meth:`close` stops a child never sent anything. Fork
    before any thread is started (the child runs only the forking thread)."""

    def __init__(self, out: str):
        self.out = out
        self.pid: int | None = None
        self._figure: dict | None = None  # drawn here at wait() where there is no child
        self._sent = False
        try:
            data_r, data_w = os.pipe()  # the figure's data: parent -> child
            status_r, status_w = os.pipe()  # why it failed: child -> parent
        except OSError:
            return
        try:
            pid = os.fork() if hasattr(os, "fork") else -1
        except OSError:
            pid = -1
        if pid == 0:
            os.close(data_w)
            os.close(status_r)
            _child(data_r, status_w, out)  # never returns
        if pid < 0:
            for fd in (data_r, data_w, status_r, status_w):
                os.close(fd)
            return
        os.close(data_r)
        os.close(status_w)
        self.pid, self._send, self._status = pid, data_w, status_r

    def send(self, figure: dict) -> None:
        """Give the child the figure's data (:func:`plan_figure`); it starts drawing."""
        self._sent = True
        if self.pid is None:
            self._figure = figure
            return
        try:
            with os.fdopen(self._send, "wb") as f:
                self._send = None
                f.write(pickle.dumps(figure, protocol=pickle.HIGHEST_PROTOCOL))
        except BrokenPipeError:  # the child ended first: wait() says why
            pass

    def wait(self) -> None:
        """Once the figure is written; a PathgraphError naming ``out`` if it could not be drawn."""
        if self.pid is None:
            if self._figure is not None:
                from pathgraph.faces.plotting import draw_plan

                draw_plan(self._figure, self.out)
            return
        self._close_send()
        with os.fdopen(self._status, "rb") as f:
            self._status = None
            why = f.read().decode(errors="replace")
        _, status = os.waitpid(self.pid, 0)
        self.pid = None
        if why or os.waitstatus_to_exitcode(status) != 0:
            raise PathgraphError(f"could not draw --plot {self.out}: {why or 'the drawing process ended'}")

    def close(self) -> None:
        """Stop a child that was sent nothing (it draws nothing: ended at once, not after its import) and reap
        it; nothing once waited for."""
        if self.pid is None:
            return
        if not self._sent:
            try:
                os.kill(self.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        self._close_send()
        if self._status is not None:
            os.close(self._status)
            self._status = None
        os.waitpid(self.pid, 0)
        self.pid = None

    def _close_send(self) -> None:
        if self._send is not None:
            os.close(self._send)
            self._send = None

    def __enter__(self) -> "Drawing":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _child(source: int, status: int, out: str) -> None:
    """The forked child: import matplotlib, read the figure's data from ``source`` until its end (none: exit),
    draw it to ``out``; any failure is written to ``status`` as one line. Exits without running the parent's
    exit handlers or flushing its buffers (os._exit)."""
    code = 0
    try:
        from pathgraph.faces.plotting import draw_plan, warm_drawing

        warm_drawing()  # matplotlib's first drawing (fonts, modules), before the data arrives
        with os.fdopen(source, "rb") as f:
            data = f.read()
        if data:
            draw_plan(pickle.loads(data), out)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, whatever it is
        code = 1
        try:
            os.write(status, f"{type(exc).__name__}: {exc}".encode())
        except OSError:
            pass
    finally:
        os._exit(code)
