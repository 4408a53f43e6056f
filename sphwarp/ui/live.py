"""The live browser viewer (viser) of a running simulation.

:class:`Viewer` splits the work over two processes, so that serving the browser never takes the
simulation's GIL (a small launch-bound run spends most of its time in Python):

- in the caller's process a *simulation thread* steps the
  :class:`~sphwarp.simulation.Simulation` as fast as it can and applies the controls' commands
  (eps, pause, step, reset) between steps, so a change acts from the next step on; when the
  display has asked and there is a new state, it copies the state into shared memory;
- a *display process* (a fresh interpreter) runs the viser server, the controls and the readout;
  it asks for the newest state at most ``fps`` times a second and streams it to every connected
  browser tab, so the browser's pace never slows the simulation.

Both kernel variants (artificial term on and off) are compiled and loaded before the simulation
starts, so toggling the term never stalls on a compile.  The display process draws through
:mod:`sphwarp.ui.display` (viser, imported there only).
"""

from __future__ import annotations

import math
import mmap
import os
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from sphwarp.analysis.fields import field_values
from sphwarp.ui.display import Display, Readout, Waitable, fmt_value, url_of


def _layout(n: int, dim: int, solid: bool) -> dict[str, tuple[int, ...]]:
    """Shapes of the snapshot arrays the simulation shares with the display process (float32)."""
    out = {"x": (n, dim), "v": (n, dim), "rho": (n,), "p": (n,)}
    if solid:
        out["S"] = (n, dim, dim)
    return out


def _views(shared, layout: dict) -> dict[str, np.ndarray]:
    """NumPy views of the shared float32 block, one per snapshot array."""
    flat = np.frombuffer(shared, dtype=np.float32)
    out, k = {}, 0
    for name, shape in layout.items():
        size = math.prod(shape)
        out[name] = flat[k : k + size].reshape(shape)
        k += size
    return out


class Viewer(Waitable):
    """A live viewer of ``sim``; call :meth:`start`, then :meth:`wait` (Ctrl-C) or :meth:`stop`.

    ``sim`` keeps running in this process (a thread), so ``viewer.sim`` is the real simulation;
    the viser server, the controls and the streaming run in a display process of their own.
    ``writer`` (an :class:`~sphwarp.io.HDF5Writer`) gets a frame every ``every`` steps and is
    closed by :meth:`stop`.  ``pause_at_step`` / ``pause_at_t`` pause the run there (play goes on).
    """

    def __init__(
        self,
        sim,
        host: str = "127.0.0.1",
        port: int = 8080,
        writer=None,
        every: int = 50,
        playing: bool = True,
        pause_at_step: int | None = None,
        pause_at_t: float | None = None,
        fps: float = 10.0,
    ):
        self.sim = sim
        self.writer = writer
        self.every = every
        self.pause_at_step = pause_at_step
        self.pause_at_t = pause_at_t
        self.playing = playing
        self.error: str | None = None
        self.steps_per_s = 0.0
        self.host = host
        self._commands: queue.Queue[Callable[[], None]] = queue.Queue()
        self._stop = threading.Event()
        self._stopped = False
        self._threads: list[threading.Thread] = []
        self._generation = 0  # counts resets: the display redraws a reset even at an unchanged step
        self.precompile()
        layout = _layout(sim.n, sim.dim, sim.state.solid)
        x0, pad = sim.initial.x, 2.0 * sim.config.dp
        spec = {
            "dim": sim.dim,
            "lo": x0.min(axis=0) - pad,
            "hi": x0.max(axis=0) + pad,
            "dp": float(sim.config.dp),
            "host": host,
            "port": port,
            "fps": min(float(fps), 20.0),
            "title": f"**{sim.config.scene}** — {sim.n} particles, {sim.dim}D, {sim.device}",
            "n": sim.n,
            "solid": sim.state.solid,
            "eps": float(sim.eps),
            "playing": playing,
            "writing": writer is not None,
            "layout": layout,
            "nbytes": max(4 * sum(math.prod(s) for s in layout.values()), 1),  # float32
        }
        self._shared, shm_fd = _shared_block(spec["nbytes"])
        self._arrays = _views(self._shared, layout)
        ours, theirs = socket.socketpair()
        self._conn = Connection(ours.detach())
        fds = (theirs.fileno(), shm_fd)
        # A fresh interpreter, not multiprocessing, so the caller's __main__ is never re-run. It
        # starts in the folder that holds this sphwarp, which `-c` puts first on its path, so it
        # imports this same sphwarp (not one in the caller's working folder). Its own session: a
        # Ctrl-C at the terminal reaches only this process, which then stops it. No GPU: it only
        # draws (and counts f05 on the CPU).
        code = "import sys; from sphwarp.ui.live import display_main; display_main(*map(int, sys.argv[1:]))"
        self._proc = subprocess.Popen(
            [sys.executable, "-c", code, *map(str, fds)],
            pass_fds=fds,
            cwd=Path(__file__).resolve().parents[2],
            env=dict(os.environ, CUDA_VISIBLE_DEVICES=""),
            stdout=subprocess.DEVNULL,
            start_new_session=True,
        )
        theirs.close()
        os.close(shm_fd)
        try:
            self._conn.send(spec)
            if not self._conn.poll(120.0):
                raise EOFError
            kind, value = self._conn.recv()
        except (EOFError, OSError):  # it ended, or gave no sign of life within 120 s
            kind, value = "failed", f"RuntimeError: the display process did not start ({self._proc.poll()})"
        if kind != "ready":
            self._end_display()
            name, _, text = value.partition(": ")
            raise (OSError if name in ("OSError", "PermissionError") else RuntimeError)(text or value)
        self.port: int = value

    @property
    def url(self) -> str:
        return url_of(self.host, self.port)

    @property
    def display_pid(self) -> int:
        """The display process's id (e.g. to measure what serving the browser costs)."""
        return self._proc.pid

    def precompile(self) -> None:
        """Compile and load the pair-loop kernels with the artificial term on and off."""
        for eps in (0.0, 1.0):
            self.sim.precompile(eps)

    # -- commands (run on the simulation thread, between steps) ----------------------------------
    def _command(self, fn: Callable[[], None]) -> None:
        self._commands.put(fn)

    def set_eps(self, eps: float) -> None:
        """The artificial-pressure epsilon from the next step on (0: the term off); with a
        ``writer``, each change is a row (t, step, eps) of the run file's ``eps_changes``."""

        def do():
            self.sim.set_eps(eps)
            self._record_eps(float(eps))

        self._command(do)

    def _record_eps(self, eps: float) -> None:
        f = getattr(self.writer, "f", None)
        if f is None:
            return
        if "eps_changes" not in f:
            ds = f.create_dataset("eps_changes", shape=(0, 3), maxshape=(None, 3), dtype="f8")
            ds.attrs["columns"] = "t, step, eps (the value from this step on; set in the viewer)"
        ds = f["eps_changes"]
        k = ds.shape[0]
        ds.resize(k + 1, axis=0)
        ds[k] = (self.sim.t, self.sim.step_count, eps)
        f.flush()

    def set_playing(self, playing: bool) -> None:
        self.playing = playing

    def step_once(self) -> None:
        """Pause, then advance exactly one step."""
        self.set_playing(False)
        self._command(lambda: self._advance(most=1))

    def reset(self) -> None:
        """Back to t = 0 and the initial positions (paused state is kept).  Refused (RuntimeError)
        while a ``writer`` records the run: its step and t would go backwards in the file."""
        if self.writer is not None:
            raise RuntimeError("Reset is off while the run is written (--out): t would go backwards")

        def do():
            self.sim.reset()
            self.error = None
            self._generation += 1

        self._command(do)

    def _receive(self, timeout: float) -> bool:
        """Act on the display's messages (up to ``timeout`` for the first); True if it asks for a frame."""
        want = False
        while self._conn.poll(timeout):
            timeout = 0.0
            msg = self._conn.recv()
            if msg[0] == "want":
                want = True
            elif msg[0] == "toggle":
                self.set_playing(not self.playing)
            elif msg[0] == "step":
                self.step_once()
            elif msg[0] == "reset" and self.writer is None:  # the button is disabled then
                self.reset()
            elif msg[0] == "eps":
                self.set_eps(msg[1])
        return want

    # -- simulation thread -----------------------------------------------------------------------
    def start(self) -> Viewer:
        if self.writer is not None and self.writer.frames == 0:
            self.writer.write()
        th = threading.Thread(target=self._sim_loop, name="sphwarp-sim", daemon=True)
        th.start()
        self._threads.append(th)
        return self

    def _advance(self, most: int | None = None) -> None:
        sim = self.sim
        # a block of steps (one graph replay where the scene allows), cut at the next frame written
        # and at a pause asked for; one step where a pause at a time is asked for
        n = 1 if self.pause_at_t is not None else (most or sim.block_steps)
        if self.writer is not None and self.every:
            n = min(n, self.every - sim.step_count % self.every)
        if self.pause_at_step is not None:
            n = min(n, max(1, self.pause_at_step - sim.step_count))
        sim.step(n)
        if self.writer is not None and self.every and sim.step_count % self.every == 0:
            self.writer.write()
        if not np.isfinite(sim.t):
            raise RuntimeError("t is not finite")

    def _sim_loop(self) -> None:
        sim = self.sim
        t_rate, s_rate = time.perf_counter(), sim.step_count
        want, shown = False, None
        while not self._stop.is_set():
            try:
                # paused: block on the pipe briefly (commands from Python come through the queue)
                want |= self._receive(0.0 if self.playing and self.error is None else 0.02)
            except (EOFError, OSError):  # the display process is gone: nothing left to show the run
                self.error = f"the display process ended (exit code {self._proc.poll()})"
                self._stop.set()
                break
            try:
                while True:
                    try:
                        self._commands.get_nowait()()
                    except queue.Empty:
                        break
                if self.playing and self.error is None:
                    self._advance()
                    if (self.pause_at_step is not None and sim.step_count >= self.pause_at_step) or (
                        self.pause_at_t is not None and sim.t >= self.pause_at_t - 1e-9 * max(1.0, sim.t)
                    ):
                        self.pause_at_step = self.pause_at_t = None
                        self.set_playing(False)
            except Exception as e:  # a failed step pauses the run and is shown; the server lives on
                self.error = f"{type(e).__name__}: {e}"
                self.playing = False
            now = time.perf_counter()
            if now - t_rate >= 0.5:
                self.steps_per_s = (sim.step_count - s_rate) / (now - t_rate)
                t_rate, s_rate = now, sim.step_count
            # a request waits for something new, so a paused run costs nothing to display
            state = (sim.step_count, self._generation, self.playing, self.error)
            if want and state != shown:
                want, shown = False, state
                self._publish()

    def _publish(self) -> None:
        """Copy the state into the shared arrays and tell the display (it reads them before asking again)."""
        sim, a = self.sim, self._arrays
        try:
            x = sim.positions()
            if not np.all(np.isfinite(x)):
                self.error = f"non-finite positions at step {sim.step_count}"
                self.playing = False
            a["x"][:] = x
            a["v"][:] = sim.velocities()
            a["rho"][:] = sim.densities()
            a["p"][:] = sim.pressures()
            if "S" in a:
                a["S"][:] = sim.stresses()
        except Exception as e:  # e.g. a device error after a failed step: show it, keep serving
            self.error = self.error or f"{type(e).__name__}: {e}"
            self.playing = False
        meta = {"t": sim.t, "step": sim.step_count, "dp": sim.dp, "gen": self._generation}
        meta.update(playing=self.playing, error=self.error, steps_per_s=self.steps_per_s)
        try:
            self._conn.send(("frame", meta))
        except OSError:
            pass  # the display is gone; the next receive notices

    # -- life cycle ------------------------------------------------------------------------------
    def _end_display(self) -> None:
        try:
            self._conn.send(("quit",))
        except OSError:
            pass
        try:
            self._proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._conn.close()

    def stop(self) -> Path | None:
        """Stop the simulation thread and the display; close the writer (last state written). Idempotent."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout=10.0)
        if not self._stopped:
            self._stopped = True
            self.closed_path = None
            if self.writer is not None:
                self.writer.write()
                self.closed_path = self.writer.close(complete=False, interrupted=True)
            self._end_display()
        return self.closed_path


def _shared_block(nbytes: int) -> tuple[mmap.mmap, int]:
    """Memory to share with the display process: its mapping here and a file descriptor for the child."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("sphwarp-snapshot")
    else:  # other POSIX systems: an unlinked temporary file
        fd, path = tempfile.mkstemp(prefix="sphwarp-snapshot-")
        os.unlink(path)
    os.ftruncate(fd, nbytes)
    return mmap.mmap(fd, nbytes), fd


def display_main(conn_fd: int, shm_fd: int) -> None:
    """Entry of the display process: serve until the viewer says quit or goes away."""
    conn = Connection(conn_fd)
    spec = conn.recv()
    shared = mmap.mmap(shm_fd, spec["nbytes"])
    try:
        display = _LiveDisplay(spec, conn, shared)
    except Exception as e:
        conn.send(("failed", f"{type(e).__name__}: {e}"))
        return
    conn.send(("ready", display.port))
    try:
        display.run()
    finally:
        display.stop_server()


class _LiveDisplay(Display):
    """The display process's side of :class:`Viewer`: server, controls, readout and the stream.

    It asks for a new state at most ``fps`` times a second (one request outstanding at a time, so
    the simulation never overwrites arrays being read), colours it and sends it to every tab.
    """

    def __init__(self, spec: dict, conn, shared):
        lo, hi = spec["lo"], spec["hi"]
        super().__init__(spec["dim"], lo, hi, spec["dp"], spec["host"], spec["port"], "sphwarp")
        self.conn = conn
        self._send_lock = threading.Lock()  # the controls' callbacks run in viser's thread pool
        self.fps = spec["fps"]
        self.arrays = _views(shared, spec["layout"])
        self.snap: dict | None = None
        self._dirty = threading.Event()
        self.eps_on_value = spec["eps"] if spec["eps"] > 0 else 0.2
        self._f05 = (float("nan"), -1.0)  # value, time computed
        self._build_gui(spec)

    def _send(self, msg: tuple) -> None:
        with self._send_lock:
            self.conn.send(msg)

    def _build_gui(self, spec: dict) -> None:
        gui = self.server.gui
        gui.add_markdown(spec["title"])
        with gui.add_folder("run"):
            self.play_button = gui.add_button("Pause" if spec["playing"] else "Play")
            self.step_button = gui.add_button("Step")
            self.reset_button = gui.add_button(
                "Reset",
                disabled=spec["writing"],
                hint="off while the run is written (--out): t would go backwards in the file"
                if spec["writing"]
                else None,
            )
        with gui.add_folder("artificial pressure"):
            self.term = gui.add_checkbox("artificial term", spec["eps"] > 0)
            self.eps_slider = gui.add_slider("eps", 0.0, 1.0, 0.01, min(self.eps_on_value, 1.0))
            self.eps_number = gui.add_number("eps (exact)", self.eps_on_value, min=0.0, step=1e-4)
        with gui.add_folder("colour"):
            self._add_colour_controls(gui, solid=spec["solid"])
        with gui.add_folder("readout"):
            self.readout = Readout(gui, ("t", "step", "steps/s", "N", "max |v|", "f05"))
        self.readout["N"] = str(spec["n"])

        self.play_button.on_click(lambda _e: self._send(("toggle",)))
        self.step_button.on_click(lambda _e: self._send(("step",)))
        self.reset_button.on_click(lambda _e: self._send(("reset",)))
        self.term.on_update(lambda _e: self._apply_eps())

        self._slider_pushed: float | None = None  # a value the exact box pushed to the slider

        @self.eps_slider.on_update
        def _(_e):
            v = float(self.eps_slider.value)
            if self._slider_pushed is not None and abs(v - self._slider_pushed) < 1e-9:
                self._slider_pushed = None  # the box's own echo: keep the box's exact digits
                return
            self.eps_number.value = v  # slider -> box, which applies it

        @self.eps_number.on_update
        def _(_e):
            v = float(self.eps_number.value)
            if not (math.isfinite(v) and v >= 0.0):
                return
            s = min(max(round(v, 2), 0.0), 1.0)
            if abs(s - float(self.eps_slider.value)) > 1e-9:
                self._slider_pushed = s
                self.eps_slider.value = s
            self._apply_eps()

    def _apply_eps(self) -> None:
        self.eps_on_value = float(self.eps_number.value)
        self._send(("eps", self.eps_on_value if self.term.value else 0.0))

    def refresh(self) -> None:
        self._dirty.set()

    def _next_frame(self, timeout: float) -> dict | None | bool:
        """The meta of the next frame (arrays copied into ``snap``), None on time-out, False on quit."""
        if not self.conn.poll(timeout):
            return None
        msg = self.conn.recv()
        if msg[0] != "frame":
            return False
        self.snap = {**{k: a.copy() for k, a in self.arrays.items()}, **msg[1]}
        return msg[1]

    def run(self) -> None:
        from sphwarp.analysis.metrics import clumping
        from sphwarp.core import quiet

        quiet.init()  # f05 runs on Warp's CPU: without the missing-CUDA warning a second time

        asked, shown, error = False, None, None
        while True:
            t0 = time.perf_counter()
            try:
                if not asked:
                    self._send(("want",))
                    asked = True
                meta = self._next_frame(1.0 / self.fps)  # paused: no frame comes; redraw if dirty
            except (EOFError, OSError):  # the viewer (or its process) is gone
                return
            if meta is False:
                return
            if meta is not None:
                asked = False
            snap = self.snap
            if snap is not None and ((snap["gen"], snap["step"]) != shown or self._dirty.is_set()):
                self._dirty.clear()
                shown = (snap["gen"], snap["step"])
                try:
                    values = field_values(self.field.value, snap["rho"], snap["p"], snap["v"], snap.get("S"))
                    self.show(snap["x"], self.colours(values))
                    now = time.perf_counter()
                    if self.dim >= 2 and snap["x"].shape[0] <= 400_000 and now - self._f05[1] > 1.0:
                        # on the CPU: this process must not start a GPU context of its own
                        self._f05 = (clumping(snap["x"], snap["dp"], device="cpu")["f05"], now)
                    r = self.readout
                    r["t"] = f"{snap['t']:.6g}"
                    r["step"] = str(snap["step"])
                    r["max |v|"] = fmt_value(float(np.linalg.norm(snap["v"], axis=1).max()))
                    r["f05"] = f"{self._f05[0]:.4f}" if self.dim >= 2 else "n/a (1D)"
                    error = None
                except Exception as e:  # the display must not die with a browser glitch
                    error = f"display: {type(e).__name__}: {e}"
            if snap is not None:
                label = "Pause" if snap["playing"] else "Play"
                if self.play_button.label != label:
                    self.play_button.label = label
                err = snap["error"] or error
                rate = "error: " + err if err else f"{snap['steps_per_s']:.0f}"
                if not snap["playing"] and not err:
                    rate = "paused"
                self.readout["steps/s"] = rate
            self.readout.flush()
            time.sleep(max(0.0, 1.0 / self.fps - (time.perf_counter() - t0)))
