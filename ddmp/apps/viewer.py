"""Live web viewer for a fit (viser; the ``viewer`` extra: ``pip install -e '.[viewer]'`` in the checkout).

Shows the input, the current output and the ground truth side by side in the part of the page
that the side panel leaves free, faces coloured by angular error against the ground truth (0 to
30 deg, the colour scale of :mod:`ddmp.apps.viz`, with its scale in the panel and a switch to plain
shading); and in the panel the iteration of how many, the time left, the loss terms and AAD, a live
curve of the loss (and the AAD), and how the fit ended: done, stopped early (by which rule, at which
iteration), interrupted or failed (with the message). Binds to localhost unless told otherwise: a
fit is nobody else's business.

The fitting loop only hands over a snapshot (:meth:`Viewer.update` stores a reference and
returns); colouring, GLB encoding and sending happen on a worker thread that always takes the
newest snapshot and drops the ones it had no time for, so a slow browser never slows the fit.
"""
from __future__ import annotations

import io
import socket
import threading
import time
from typing import Optional

import numpy as np

from ..errors import InputError
from ..mesh import Mesh
from ..metrics import face_angle_errors
from ..run.hooks import OnMesh
from .viz import ERROR_RANGE_DEG, error_colors

#: the plain shading: a mid blue-grey, so that flat-shaded faces on the white page differ enough
#: in brightness to show sharp edges (a near-white grey washes them out)
GREY = (128, 146, 172)


def _viser():
    try:
        import trimesh
        import viser
    except ImportError:
        raise InputError("the live viewer needs viser: in the ddmp checkout, pip install -e '.[viewer]' "
                         "(or make install-extras)") from None
    return viser, trimesh


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (for tests and ``--port 0``)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def face_colors(errors: Optional[np.ndarray], n_faces: int, cmap: str = "jet") -> np.ndarray:
    """RGBA uint8 per face: ``errors`` (deg) on ``ERROR_RANGE_DEG``, or flat grey. ``[N_f, 4]``."""
    if errors is None:
        rgba = np.empty((n_faces, 4), np.uint8)
        rgba[:, :3], rgba[:, 3] = GREY, 255
        return rgba
    return error_colors(errors, cmap, bytes=True)


def glb(V: np.ndarray, F: np.ndarray, rgba: np.ndarray) -> bytes:
    """A flat-shaded, per-face coloured GLB: every face gets its own three corners so that a
    face's colour and normal do not bleed into its neighbours."""
    _, trimesh = _viser()
    corners = V[F].reshape(-1, 3).astype(np.float32)
    tm = trimesh.Trimesh(corners, np.arange(3 * len(F)).reshape(-1, 3), process=False,
                         vertex_colors=np.repeat(rgba, 3, axis=0))
    with io.BytesIO() as buf:
        tm.export(buf, file_type="glb")
        return buf.getvalue()


class Viewer:
    """A viser server showing one fit.

    Args:
        noisy: the input mesh (input frame).
        gt: optional ground truth with the same faces; enables error colours and AAD.
        host: interface to bind; ``127.0.0.1`` by default (``0.0.0.0`` exposes it to the network).
        port: TCP port; 0 picks a free one.
    """

    def __init__(self, noisy: Mesh, gt: Optional[Mesh] = None, host: str = "127.0.0.1", port: int = 8080):
        viser, _ = _viser()
        self.noisy, self.gt = noisy, gt
        self.F = noisy.F
        try:
            self.server = viser.ViserServer(host=host, port=port or free_port(host), verbose=False)
        except OSError as exc:
            raise InputError(f"viewer: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
        self.host, self.port = host, self.server.get_port()
        # the panel as a side bar beside the 3D view, not floating over it; it can be collapsed
        self.server.gui.configure_theme(control_width="medium", show_share_button=False)
        self.server.gui.main_panel.dock_right()
        self.colored = gt is not None
        # side by side along x, one bounding-box width plus a gap apart
        extent = np.ptp(noisy.V, axis=0)
        self._center = 0.5 * (noisy.V.max(0) + noisy.V.min(0))
        self._scale = 1.0 / max(float(extent.max()), 1e-12)
        self._step = 1.25 * float(extent[0]) * self._scale
        panels = ["input", "output"] + (["ground truth"] if gt is not None else [])
        self._offset = {name: (i - (len(panels) - 1) / 2) * self._step for i, name in enumerate(panels)}
        self._show("input", noisy.V)
        self._show("output", noisy.V)
        if gt is not None:
            self._show("ground truth", gt.V, errors=False)
        self._frame(len(panels))
        self._panel(gt is not None)
        self._latest, self._final = None, None
        self.total, self.rule = None, None      # the fit's iterations and its stop rule (ViewerHook sets them)
        self._started = None                    # (time, iteration) of the first snapshot, for the time left
        self.shown = 0                  # the last iteration drawn (tests, and a final wait)
        self.ended: Optional[str] = None  # how the fit ended, once said
        self._last = (0, {})
        self._wake = threading.Condition()
        self._closed = False
        self._worker = threading.Thread(target=self._run, name="ddmp-viewer", daemon=True)
        self._worker.start()

    def _frame(self, n_panels: int) -> None:
        """The initial camera: in front of the row of meshes, a little above, far enough back that
        the row fills at most 80 % of the width of a view as narrow as 1.2 times its height (a
        1280 x 800 page less the side bar)."""
        half_width = 0.5 * self._step * n_panels / 0.8
        tan_h = 1.2 * np.tan(0.5 * self.server.initial_camera.fov)
        d = half_width / tan_h + 0.5                      # + the meshes' own depth (unit scale)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.initial_camera.position = (0.0, -0.92 * d, 0.39 * d)

    def _panel(self, scored: bool) -> None:
        gui = self.server.gui
        with gui.add_folder("ddmp") as folder:
            self._status = gui.add_markdown("waiting for the first iteration")
        # the curve is made at the second snapshot: a plot made empty keeps an empty x range, one of a
        # single sample stacks its legend down the box
        self._folder, self._curve = folder, None
        if scored:
            with gui.add_folder("colours"):
                gui.add_markdown(f"angular error to the ground truth, {ERROR_RANGE_DEG[0]:g} (blue) to "
                                 f"{ERROR_RANGE_DEG[1]:g} deg (red) and above")
                gui.add_image(colour_bar(), format="png")
                toggle = gui.add_checkbox("error colours", True, hint="off: plain shading")

                @toggle.on_update
                def _(_event):
                    self.colored = toggle.value
                    self._redraw()
        self._history = ([], [], [])            # iterations, loss, AAD

    def _redraw(self) -> None:
        self._show("input", self.noisy.V)
        self._show("output", self._last_V if getattr(self, "_last_V", None) is not None else self.noisy.V)
        if self.gt is not None:
            self._show("ground truth", self.gt.V, errors=False)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def status(self) -> str:
        """The side panel's text as shown now (markdown): iteration, loss terms, AAD."""
        return self._status.content

    def _errors(self, V: np.ndarray) -> Optional[np.ndarray]:
        return None if self.gt is None else face_angle_errors(V, self.gt.V, self.F).numpy()

    def _show(self, name: str, V: np.ndarray, errors=True) -> Optional[np.ndarray]:
        """Draw ``V`` in the panel ``name``; returns its face errors (deg) when scored."""
        e = self._errors(V) if errors else None
        X = (V - self._center) * self._scale
        X[:, 0] += self._offset[name]
        shown = e if self.colored else None
        self.server.scene.add_glb(f"/{name.replace(' ', '_')}", glb(X, self.F, face_colors(shown, len(self.F))))
        self.server.scene.add_label(f"/{name.replace(' ', '_')}_label", name,
                                    position=(self._offset[name], 0.0, 0.6))
        return e

    def update(self, iteration: int, V: np.ndarray, record: dict) -> None:
        """Hand over the current output (input frame) and the iteration's record; returns at once."""
        with self._wake:
            if self._started is None:
                self._started = (time.perf_counter(), iteration)
            self._latest = (iteration, V, dict(record), self._left(iteration))
            self._wake.notify()

    def finish(self, iteration: int, error: Optional[BaseException] = None) -> None:
        """Say how the fit ended, after the last snapshot is drawn: done, stopped early (by its
        rule), interrupted or failed (with the message)."""
        if isinstance(error, KeyboardInterrupt):
            text = f"**interrupted** at iteration {iteration}"
        elif error is not None:
            why = str(error).splitlines()[0] if str(error) else type(error).__name__
            text = f"**failed** at iteration {iteration}: {why}"
        elif self.total is not None and iteration < self.total:
            text = f"**stopped early** at iteration {iteration} of {self.total}, by the {self.rule} rule"
        else:
            text = f"**done**: {iteration} iterations"
        with self._wake:
            self._final = text
            self._wake.notify()

    def _left(self, iteration: int) -> Optional[float]:
        """Seconds left at the rate since the first snapshot (``None`` before there is one)."""
        if self.total is None or self._started is None or iteration <= self._started[1]:
            return None
        t0, it0 = self._started
        return (time.perf_counter() - t0) / (iteration - it0) * (self.total - iteration)

    def _run(self) -> None:
        while True:
            with self._wake:
                while self._latest is None and self._final is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                latest, self._latest = self._latest, None
                final = self._final if latest is None else None
            try:
                if latest is not None:
                    self._draw(*latest)
                elif final is not None:
                    self._final = None
                    iteration, record = self._last
                    self._status.content = _status_text(iteration, record, self.total) + "  \n" + final
                    self.ended = final
            except Exception:           # a browser that went away must not kill the fit
                pass

    def _draw(self, iteration: int, V: np.ndarray, record: dict, left: Optional[float]) -> None:
        self._last_V = V
        e = self._show("output", V)
        if e is not None:               # the AAD of exactly the mesh on screen
            record["aad_deg"] = float(e.mean())
        self._last = (iteration, record)
        self._status.content = _status_text(iteration, record, self.total, left)
        its, loss, aad = self._history
        its.append(iteration), loss.append(record.get("loss", float("nan"))), aad.append(record.get("aad_deg"))
        spec = _curve_spec(self.gt is not None, its, loss, aad, self.total or iteration)
        if self._curve is None and len(its) < 2:
            pass                        # one sample draws no line, and uPlot squashes its legend down the box
        elif self._curve is None:
            with self._folder:
                self._curve = self.server.gui.add_uplot(**spec, aspect=1.6)
        else:
            self._curve.data = spec["data"]
        self.shown = iteration

    def hook(self, every: int = 10) -> "ViewerHook":
        """The hook that feeds this viewer during a fit (``denoise(..., hooks=[viewer.hook()])``)."""
        return ViewerHook(self, every)

    def serve_until_interrupted(self) -> None:
        """Keep serving the last mesh until Ctrl-C (``ddmp denoise --viewer --keep-viewer``)."""
        import sys
        import time
        print(f"viewer: still serving {self.url}; Ctrl-C to quit", file=sys.stderr)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        """Stop the worker and the server (idempotent)."""
        with self._wake:
            if self._closed:
                return
            self._closed = True
            self._wake.notify()
        self._worker.join(timeout=5)
        self.server.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ViewerHook(OnMesh):
    """Feeds a :class:`Viewer`: the output every ``every`` iterations, the fit's length and stop
    rule, and at the end how the fit ended."""

    def __init__(self, viewer: Viewer, every: int = 10):
        super().__init__(viewer.update, every)
        self.viewer, self.iteration = viewer, 0

    def __call__(self, iteration, record, state):
        cfg = state.config
        self.viewer.total, self.viewer.rule = cfg.iterations, (cfg.stop_rule if cfg.stop_rule != "off" else None)
        self.iteration = iteration
        super().__call__(iteration, record, state)

    def close(self, error):
        self.viewer.finish(self.iteration, error)


def colour_bar(width: int = 240, height: int = 14) -> np.ndarray:
    """The error scale as an RGB image ``[height, width, 3]`` uint8, low to high, left to right."""
    errors = np.linspace(*ERROR_RANGE_DEG, width)
    row = error_colors(errors, bytes=True)[:, :3]
    return np.repeat(row[None], height, axis=0)


def _curve_spec(scored: bool, its: list, loss: list, aad: list, total: int) -> dict:
    """The uPlot arguments of the live curve over ``[0, total]`` iterations: the loss (left axis)
    and, with a ground truth, the AAD (right axis)."""
    x = np.asarray(its, dtype=float)
    data = [x, np.asarray(loss, dtype=float)]
    series = [{"label": "iteration"}, {"label": "loss", "stroke": "#1f77b4", "width": 2, "scale": "loss"}]
    axes = [{"label": "iteration"}, {"scale": "loss", "label": "loss"}]
    if scored:
        data.append(np.asarray([np.nan if a is None else a for a in aad], dtype=float))
        series.append({"label": "AAD (deg)", "stroke": "#d62728", "width": 2, "scale": "deg"})
        axes.append({"scale": "deg", "side": 1, "label": "AAD (deg)", "grid": {"show": False}})
    return {"data": tuple(data), "series": tuple(series), "axes": tuple(axes),
            "scales": {"x": {"time": False, "auto": False, "range": [0, total]}, "loss": {"auto": True},
                       "deg": {"auto": True}}}


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def _status_text(iteration: int, record: dict, total: Optional[int] = None, left: Optional[float] = None) -> str:
    head = f"**iteration** {iteration}" + (f" of {total}" if total else "")
    head += f", about {_duration(left)} left" if left is not None else ""
    lines = [head, f"loss {record.get('loss', float('nan')):.4g}"]
    lines += [f"{k} {v:.4g}" for k, v in record.items() if k.startswith("E_")]
    if "aad_deg" in record:
        lines.append(f"**AAD** {record['aad_deg']:.2f} deg")
    return "  \n".join(lines)
