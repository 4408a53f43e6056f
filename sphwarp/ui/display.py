"""The viser display shared by the live and the replay viewer: server, camera, point cloud,
colour controls, colour bar and readout.

viser is imported here only, lazily (:func:`import_viser`): ``import sphwarp`` and headless runs do
not need it.
"""

from __future__ import annotations

import errno
import html
import ipaddress
import math
import socket
import threading
import time
from types import ModuleType

import numpy as np

from sphwarp.analysis.fields import FIELDS, SOLID_FIELDS
from sphwarp.ui.colors import colormap

MAX_POINTS = 500_000  # clouds above this are subsampled for display (the simulation is not)

# Opening the viewer in a headless Chromium (the browser tests, tools/viewer_cost.py, scripted
# screenshots): no GPU, WebGL in software (SwiftShader), no background traffic (which would try
# to reach the internet).
HEADLESS_CHROMIUM_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
)


def import_viser() -> ModuleType:
    """The viser module, or a one-line RuntimeError saying how to install it."""
    try:
        import viser
    except ImportError as e:  # pragma: no cover - viser is a dependency, absent on some GPU hosts
        raise RuntimeError("the viewer needs viser: pip install viser") from e
    return viser


WILDCARD_HOSTS = ("0.0.0.0", "::", "")


def _resolve(host: str, port: int, timeout: float) -> list:
    """getaddrinfo for a server on ``host``, in a thread so that a slow resolver cannot hang us."""
    box: list = []

    def look_up():
        try:
            flags = socket.AI_PASSIVE
            box.append(socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM, flags=flags))
        except (OSError, UnicodeError) as e:
            box.append(e)

    th = threading.Thread(target=look_up, daemon=True)
    th.start()
    th.join(timeout)
    if not box:
        raise OSError(f"host {host!r}: no answer from the name resolver within {timeout:g} s")
    if isinstance(box[0], Exception):
        e = box[0]
        raise OSError(f"host {host!r}: {getattr(e, 'strerror', None) or e}")
    return box[0]


def is_loopback(infos: list) -> bool:
    """True if every address of a getaddrinfo answer is a loopback one."""
    return all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback for i in infos)


def resolve_host(host: str, port: int, timeout: float = 5.0) -> list:
    """The addresses a server on ``host`` would listen on (getaddrinfo), within ``timeout``, or a
    one-line OSError."""
    return _resolve(host, port, timeout)


def check_address(host: str, port: int, timeout: float = 5.0, infos: list | None = None) -> bool:
    """Check that a server can listen on ``host``:``port`` (port 0: any free one), within
    ``timeout``; True if every address of ``host`` is a loopback one.  Raises a one-line OSError
    for a host that does not resolve, an address not of this machine or a port in use.  (viser
    itself would silently try the next port, or loop over ports for ever on a bad host.)"""
    infos = infos if infos is not None else _resolve(host, port, timeout)
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            if family == socket.AF_INET6:
                s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
            try:
                s.bind(addr)
                s.listen(1)
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    raise OSError(
                        f"port {port} is in use on {addr[0]} (pass --port 0 for any free port)"
                    ) from None
                raise OSError(f"cannot listen on {addr[0]}:{port}: {e.strerror or e}") from None
    return is_loopback(infos)


def url_of(host: str, port: int) -> str:
    """The address to open: the machine's name for an all-interfaces host, IPv6 in brackets."""
    if host in WILDCARD_HOSTS:
        host = socket.gethostname()
    elif ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/"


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

    def wait(self, requested=None) -> None:
        """Block until Ctrl-C, :meth:`stop` or ``requested()`` (a stop asked for by a signal
        handler that only sets a flag); KeyboardInterrupt propagates after stopping."""
        try:
            while not self._stop.is_set() and not (requested and requested()):
                time.sleep(0.1)
        finally:
            self.stop()


class Display(Waitable):
    """The parts shared by the live and the replay viewer: server, camera, cloud, colour controls."""

    def __init__(self, dim: int, extent_lo, extent_hi, dp: float, host: str, port: int, title: str):
        viser = import_viser()
        self.dim = dim
        self.dp = float(dp)
        check_address(host, port)
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        if port and self.server.get_port() != port:  # taken between the check and now
            self.server.stop()
            raise OSError(f"port {port} is in use (pass --port 0 for any free port)")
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
        return url_of(self.host, self.port)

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
