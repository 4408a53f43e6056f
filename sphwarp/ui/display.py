"""The viser display shared by the live and the replay viewer: server, camera, point cloud,
colour controls, colour bar and readout.

viser is imported here only, lazily (:func:`import_viser`): ``import sphwarp`` and headless runs do
not need it.
"""

from __future__ import annotations

import html
import math
import threading
import time
from types import ModuleType

import numpy as np

from sphwarp.analysis.fields import FIELDS, SOLID_FIELDS
from sphwarp.ui.colors import colormap

MAX_POINTS = 500_000  # clouds above this are subsampled for display (the simulation is not)


def import_viser() -> ModuleType:
    """The viser module, or a one-line RuntimeError saying how to install it."""
    try:
        import viser
    except ImportError as e:  # pragma: no cover - viser is a dependency, absent on some GPU hosts
        raise RuntimeError("the viewer needs viser: pip install viser") from e
    return viser


def pad3(x: np.ndarray) -> np.ndarray:
    """float32 (N, 3) positions from (N, D): viser draws in 3D (1D and 2D lie in z = 0)."""
    out = np.zeros((x.shape[0], 3), dtype=np.float32)
    out[:, : x.shape[1]] = x
    return out


def fmt_value(v: float) -> str:
    """A readout number: 4 significant digits, or inf / nan as they are."""
    return f"{v:.4g}" if math.isfinite(v) else str(v)


class Readout:
    """Name -> value lines in one HTML block (one message per update; ``data-readout`` names them)."""

    def __init__(self, gui, names):
        self.values = dict.fromkeys(names, "")
        self.html = gui.add_html("")
        self._sent = ""

    def __getitem__(self, name: str) -> str:
        return self.values[name]

    def __setitem__(self, name: str, value: str) -> None:
        self.values[name] = value

    def flush(self) -> None:
        rows = "".join(
            f'<tr><td style="opacity:0.7;padding-right:1em">{html.escape(k)}</td>'
            f'<td data-readout="{html.escape(k)}" style="font-family:monospace">{html.escape(v)}</td></tr>'
            for k, v in self.values.items()
        )
        content = f'<table style="font-size:0.85em;margin:0 0.5em">{rows}</table>'
        if content != self._sent:
            self._sent = content
            self.html.content = content


class Waitable:
    """``wait()`` for the objects with a ``_stop`` event and a ``stop()``."""

    def wait(self) -> None:
        """Block until Ctrl-C or :meth:`stop` (KeyboardInterrupt propagates after stopping)."""
        try:
            while not self._stop.is_set():
                time.sleep(0.2)
        finally:
            self.stop()


class Display(Waitable):
    """The parts shared by the live and the replay viewer: server, camera, cloud, colour controls."""

    def __init__(self, dim: int, extent_lo, extent_hi, dp: float, host: str, port: int, title: str):
        viser = import_viser()
        self.dim = dim
        self.dp = float(dp)
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        self.host = host
        self._cloud = None
        self._lock = threading.Lock()
        self._colorbar_html = ""
        self._range = (0.0, 1.0)
        self._setup_camera(np.asarray(extent_lo, float), np.asarray(extent_hi, float))

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}/"

    def _setup_camera(self, lo: np.ndarray, hi: np.ndarray) -> None:
        lo3, hi3 = np.zeros(3), np.zeros(3)
        lo3[: lo.size], hi3[: hi.size] = lo, hi
        centre = 0.5 * (lo3 + hi3)
        half = max(0.5 * float(np.max(hi3 - lo3)), 1e-6)
        cam = self.server.initial_camera
        if self.dim < 3:  # top-down onto the x-y plane (1D: the x axis), +y up on screen
            self.server.scene.set_up_direction("+y")
            dist = 1.15 * half / math.tan(math.radians(37.5))
            cam.look_at = tuple(centre)
            cam.position = (centre[0], centre[1], centre[2] + dist)
            cam.up = (0.0, 1.0, 0.0)
        else:
            dist = 2.2 * half / math.tan(math.radians(37.5))
            cam.look_at = tuple(centre)
            cam.position = tuple(centre + dist * np.array([0.6, -0.8, 0.5]) / np.linalg.norm([0.6, 0.8, 0.5]))
        cam.near = dist * 1e-3
        cam.far = dist * 20.0

    def _add_colour_controls(self, gui, solid: bool = False) -> None:
        self.field = gui.add_dropdown(
            "colour by", SOLID_FIELDS if solid else FIELDS, initial_value="pressure"
        )
        self.auto_range = gui.add_checkbox("auto range", True)
        self.range_min = gui.add_number("range min", 0.0, step=1e-6)
        self.range_max = gui.add_number("range max", 1.0, step=1e-6)
        self.colorbar = gui.add_html("")
        self.point_size = gui.add_slider("point size (dp)", 0.1, 3.0, 0.05, 0.9)

        @self.auto_range.on_update
        def _(_e):
            if not self.auto_range.value:  # freeze the current range in the boxes
                self.range_min.value, self.range_max.value = self._range
            self.refresh()

        for h in (self.field, self.range_min, self.range_max, self.point_size):
            h.on_update(lambda _e: self.refresh())

    def refresh(self) -> None:  # redraw with the current settings; overridden
        pass

    def colours(self, values: np.ndarray) -> np.ndarray:
        """uint8 RGB per particle with the chosen range; updates the colour bar."""
        if self.auto_range.value:
            finite = values[np.isfinite(values)]
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        else:
            lo, hi = float(self.range_min.value), float(self.range_max.value)
        if hi <= lo:
            hi = lo + max(abs(lo) * 1e-6, 1e-12)
        self._range = (lo, hi)
        self._update_colorbar(lo, hi)
        return colormap((values - lo) / (hi - lo))

    def _update_colorbar(self, lo: float, hi: float) -> None:
        stops = ", ".join(
            f"rgb({r},{g},{b}) {100 * k / 8:.0f}%"
            for k, (r, g, b) in enumerate(colormap(np.linspace(0, 1, 9)))
        )
        html = (
            f'<div style="font-size:0.8em;padding:0 0.5em"><div>{self.field.value}</div>'
            f'<div style="height:12px;border-radius:3px;background:linear-gradient(to right, {stops})"></div>'
            f'<div style="display:flex;justify-content:space-between"><span>{fmt_value(lo)}</span>'
            f"<span>{fmt_value(0.5 * (lo + hi))}</span><span>{fmt_value(hi)}</span></div></div>"
        )
        if html != self._colorbar_html:
            self._colorbar_html = html
            self.colorbar.content = html

    def show(self, x: np.ndarray, colours: np.ndarray) -> None:
        """Stream positions (N, D) and colours to every tab (one atomic update)."""
        pts = pad3(x)
        if pts.shape[0] > MAX_POINTS:
            keep = slice(None, None, int(math.ceil(pts.shape[0] / MAX_POINTS)))
            pts, colours = pts[keep], colours[keep]
        size = 0.5 * float(self.point_size.value) * self.dp  # viser draws about twice point_size
        with self._lock, self.server.atomic():
            if self._cloud is None or self._cloud.points.shape != pts.shape:
                if self._cloud is not None:
                    self._cloud.remove()
                self._cloud = self.server.scene.add_point_cloud(
                    "/particles",
                    pts,
                    colours,
                    point_size=size,
                    point_shape="circle",
                    precision="float32",
                    point_shading="flat",
                )
            else:
                self._cloud.points = pts
                self._cloud.colors = colours
                if self._cloud.point_size != size:
                    self._cloud.point_size = size

    def stop_server(self) -> None:
        self.server.stop()
