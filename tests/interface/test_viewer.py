"""The live viewer and the replay in a real headless Chromium (Debian's, driven by Python playwright).

No mocked browser or server: the tests start :class:`sphwarp.ui.viewer.Viewer` on a free port, open
it in Chromium, work the controls by their labels and assert on the running Simulation object.
Skipped (with the reason) only where /usr/bin/chromium or playwright is missing; CI installs both.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.analysis.metrics import clumping
from sphwarp.ui.display import HEADLESS_CHROMIUM_FLAGS


def default_sigint() -> None:
    """In the child: Ctrl-C's default action, even where pytest runs as a background job (which
    starts with SIGINT ignored, and Python then installs no KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


CHROMIUM = os.environ.get("SPHWARP_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_FLAGS = list(HEADLESS_CHROMIUM_FLAGS)

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover
    sync_playwright = None

needs_browser = pytest.mark.skipif(
    sync_playwright is None or not (os.path.exists(CHROMIUM) or shutil.which(CHROMIUM)),
    reason=f"browser tests need the playwright package and Chromium at {CHROMIUM} "
    "(apt-get install -y chromium; pip install -e .[dev])",
)


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS)
        yield b
        b.close()


def wait_for(cond, timeout=20.0, what="condition"):
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def readout(page, name: str) -> str:
    """A value of the viewer's readout table (its cells carry ``data-readout=NAME``)."""
    cell = page.locator(f'[data-readout="{name}"]')
    return cell.inner_text() if cell.count() else ""


def control(page, label: str):
    """The element a viser control's ``<label for=ID>`` names (an input, or a slider's root)."""
    target = page.locator("label", has=page.get_by_text(label, exact=True)).first.get_attribute("for")
    return page.locator(f'[id="{target}"]')


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.goto(url)
    page.locator("canvas").first.wait_for(timeout=20_000)
    return page


def close_toast(page) -> None:
    """viser's "Software WebGL rendering detected" notice covers part of the canvas."""
    try:
        page.get_by_text("Software WebGL rendering detected").wait_for(timeout=3000)
        page.locator(".mantine-Notification-closeButton, button.mantine-CloseButton-root").first.click()
    except Exception:
        pass


def canvas_colours(page) -> int:
    """Distinct colours in a screenshot of the 3D view (left of the control panel)."""
    img = page.screenshot(clip={"x": 0, "y": 0, "width": 900, "height": 800})
    import io

    import imageio.v2 as imageio

    a = imageio.imread(io.BytesIO(img))[..., :3].reshape(-1, 3)
    return len(np.unique(a[:: max(1, len(a) // 200_000)], axis=0))


@pytest.fixture
def viewer_of(device):
    """``viewer_of(scene, overrides, **viewer_kwargs)``: a started Viewer on a free port (stopped after)."""
    from sphwarp.ui.viewer import Viewer

    made = []

    def make(scene="disk", overrides=None, **kw):
        sim = Simulation.from_scene(scene, overrides or {}, device=device)
        v = Viewer(sim, port=0, **kw).start()
        made.append(v)
        return v

    yield make
    for v in made:
        v.stop()


def test_viewer_runs_without_browser(viewer_of, report, make_sim):
    """The viewer's simulation runs with no browser attached and stops exactly at pause_at_step.

    Also reports steps/s bare and in the viewer (first in the file, before Chromium starts; best of
    two): speed is measured, never asserted (tools/viewer_cost.py gives the careful figure)."""
    bare = make_sim("disk")
    bare.step(20)
    bare_rate = 0.0
    for _ in range(2):
        t0 = time.perf_counter()
        bare.step(100)
        bare_rate = max(bare_rate, 100 / (time.perf_counter() - t0))
    v = viewer_of("disk", playing=False)
    rate = 0.0
    for _ in range(2):
        start = v.sim.step_count
        v.pause_at_step = start + 120
        v.set_playing(True)
        wait_for(lambda start=start: v.sim.step_count >= start + 20, what="warm-up")
        s0, t0 = v.sim.step_count, time.perf_counter()
        wait_for(lambda: not v.playing, timeout=60, what="100 steps")
        rate = max(rate, (v.sim.step_count - s0) / (time.perf_counter() - t0))
        assert v.sim.step_count == start + 120
    report["disk steps/s bare"] = bare_rate
    report["disk steps/s in viewer, no browser"] = rate


@needs_browser
def test_page_loads_particles_drawn_t_advances_tabs(browser, viewer_of, report):
    v = viewer_of("disk", playing=True)
    t0 = time.perf_counter()
    page = open_page(browser, v.url)
    wait_for(lambda: canvas_colours(page) > 20, what="particles drawn on the canvas")
    report["viewer page load to first frame (s)"] = time.perf_counter() - t0
    close_toast(page)
    assert canvas_colours(page) > 20  # particles in the colour map over the background
    t1 = float(wait_for(lambda: readout(page, "t"), what="readout t"))
    time.sleep(0.6)
    wait_for(lambda: float(readout(page, "t")) > t1, what="t advancing in the readout")
    assert readout(page, "N") == str(v.sim.n)
    assert float(wait_for(lambda: readout(page, "steps/s").replace("paused", ""), what="rate")) > 0
    # a second tab sees the same run; closing both leaves the simulation running
    page2 = open_page(browser, v.url)
    wait_for(lambda: readout(page2, "t") and float(readout(page2, "t")) > t1, what="t in the second tab")
    # from t = 0 again, playing: the disk in tension sheds a particle past its domain near
    # t = 7.7 (step ~7400), which a fast machine reaches by now, and a blow-up pauses the run
    v.reset()
    wait_for(lambda: v.error is None and v.sim.t < 1.0, what="the reset")
    v.set_playing(True)  # (after a blow-up only Reset continues, then Play)
    page.close()
    page2.close()
    s = v.sim.step_count
    wait_for(lambda: v.sim.step_count > s + 20, what="the run going on with no tab open")
    assert v.error is None


@needs_browser
def test_pause_step_reset(browser, viewer_of):
    v = viewer_of("disk", playing=True)
    sim = v.sim
    page = open_page(browser, v.url)
    close_toast(page)
    wait_for(lambda: sim.step_count > 10, what="running")
    page.get_by_role("button", name="Pause").click()
    wait_for(lambda: not v.playing, what="paused")
    time.sleep(0.2)
    s, t = sim.step_count, sim.t
    time.sleep(0.5)
    assert (sim.step_count, sim.t) == (s, t)
    wait_for(lambda: readout(page, "step") == str(s), what="readout showing the paused step")
    shown_t = readout(page, "t")
    time.sleep(0.4)
    assert readout(page, "t") == shown_t  # t stops in the page too
    page.get_by_role("button", name="Step").click()
    wait_for(lambda: sim.step_count == s + 1, what="one step")
    time.sleep(0.5)
    assert sim.step_count == s + 1 and sim.t == pytest.approx(t + sim.config.dt)
    wait_for(lambda: readout(page, "step") == str(s + 1), what="readout after a step")
    page.get_by_role("button", name="Reset").click()
    wait_for(lambda: sim.step_count == 0, what="reset")
    assert sim.t == 0.0
    np.testing.assert_allclose(sim.positions(), sim.initial.x, atol=1e-7)
    wait_for(lambda: readout(page, "t") == "0" and readout(page, "step") == "0", what="readout after reset")
    assert not v.playing
    page.get_by_role("button", name="Play").click()
    wait_for(lambda: sim.step_count > 5, what="playing again")
    page.close()


STEPS = 100  # the disk's physics over 1000 steps is tests/validation/test_disk.py's


@needs_browser
def test_eps_control_changes_simulation_and_physics(browser, viewer_of, make_sim, report):
    """The one eps box sets the running simulation's eps (0: the kernel variant without the term; a
    negative value is refused and the box shows the value in use), and the run that follows is, bit
    for bit, a plain run at that eps; the f05 readout is the clumping of the state shown.  A noisy
    disk, so that f05 > 0."""
    scene = {"eps": 0.2, "noise": 0.3}
    v = viewer_of("disk", scene, playing=False, pause_at_step=STEPS)
    sim = v.sim
    page = open_page(browser, v.url)
    close_toast(page)
    box = page.get_by_label("eps", exact=True)
    box.fill("0.3571")
    box.press("Enter")
    wait_for(lambda: sim.eps == pytest.approx(0.3571), what="eps from the box in the simulation")
    box.fill("-1")
    box.press("Enter")
    wait_for(lambda: box.input_value() == "0.3571", what="a negative eps refused in the box")
    assert sim.eps == pytest.approx(0.3571)
    box.fill("0.2")
    box.press("Enter")
    wait_for(lambda: sim.eps == pytest.approx(0.2), what="eps back to 0.2")
    t0 = time.perf_counter()
    page.get_by_role("button", name="Play").click()
    wait_for(lambda: sim.step_count >= STEPS and not v.playing, timeout=60, what=f"{STEPS} steps, term on")
    report["viewer disk steps/s (browser attached)"] = STEPS / (time.perf_counter() - t0)
    assert sim.step_count == STEPS and sim.eps == 0.2
    plain = {eps: make_sim("disk", {**scene, "eps": eps}) for eps in (0.2, 0.0)}
    for p in plain.values():
        p.run(steps=STEPS)
    x_on = sim.positions()
    np.testing.assert_array_equal(x_on, plain[0.2].positions())
    np.testing.assert_array_equal(sim.densities(), plain[0.2].densities())
    f05 = {eps: f"{clumping(p.positions(), p.config.dp)['f05']:.4f}" for eps, p in plain.items()}
    assert f05[0.0] != "0.0000"
    # the paused frame's own f05, as `sphwarp check` counts it
    wait_for(lambda: readout(page, "f05") == f05[0.2], what="the f05 of the paused state in the readout")

    page.get_by_role("button", name="Reset").click()
    wait_for(lambda: sim.step_count == 0, what="reset")
    box.fill("0")
    box.press("Enter")
    wait_for(lambda: sim.eps == 0.0, what="term off in the simulation")
    assert not sim.features.artificial_pressure  # the kernel variant without the term
    page.get_by_role("button", name="Play").click()  # the pause at STEPS is armed again by Reset
    wait_for(lambda: sim.step_count >= STEPS and not v.playing, timeout=60, what=f"{STEPS} steps, term off")
    x_off = sim.positions()
    np.testing.assert_array_equal(x_off, plain[0.0].positions())
    assert np.abs(x_off - x_on).max() > 1e-3 * sim.config.dp  # the term really changed the run
    wait_for(lambda: readout(page, "f05") == f05[0.0], what="the f05 of the eps = 0 run in the readout")
    page.close()


@needs_browser
def test_remedy_controls_switch_the_running_simulation(browser, viewer_of, make_sim):
    """The kernel dropdown and the TIC checkbox of the artificial-pressure folder switch the
    running simulation (Simulation.set_remedy); the run goes on and is, bit for bit, a plain run in
    those settings.  A small disk, 20 steps."""
    scene, steps = {"radius": 0.05, "noise": 0.3}, 20
    v = viewer_of("disk", scene, playing=False, pause_at_step=steps)
    sim = v.sim
    page = open_page(browser, v.url)
    close_toast(page)
    control(page, "kernel").click()
    page.get_by_role("option", name="wendland_c2", exact=True).click()
    wait_for(lambda: sim.remedy["kernel"] == "wendland_c2", what="the kernel from the page in the simulation")
    control(page, "TIC").check()
    wait_for(lambda: sim.remedy["tic"], what="TIC from the page in the simulation")
    assert sim.features.kernel == "wendland_c2" and sim.features.tic
    assert sim.remedy["shifting"] == "off"
    page.get_by_role("button", name="Play").click()
    wait_for(lambda: sim.step_count >= steps and not v.playing, timeout=60, what=f"{steps} steps")
    assert sim.step_count == steps and v.error is None
    plain = make_sim("disk", {**scene, "kernel": "wendland_c2", "tic": True})
    plain.run(steps=steps)
    np.testing.assert_array_equal(sim.positions(), plain.positions())
    page.close()


def test_viewer_same_run_as_without(tmp_path, device):
    """`sphwarp run disk --set eps=0 --out F` and the same with --view (Play, then the pause at the
    scene's t_end): the same steps (the last one shortened to land on t_end), bit for bit, and the
    same frames written."""
    from sphwarp.io import HDF5Writer, read_run
    from sphwarp.ui.viewer import Viewer

    over = {"eps": 0.0, "t_end": 0.3}
    plain = Simulation.from_scene("disk", over, device=device)
    with HDF5Writer(tmp_path / "plain.h5", plain) as w:
        plain.run(every=50, callback=w.write)
    sim = Simulation.from_scene("disk", over, device=device)
    writer = HDF5Writer(tmp_path / "view.h5", sim)
    v = Viewer(sim, port=0, writer=writer, every=50, pause_at_t=sim.config.t_end).start()
    try:
        time.sleep(0.5)
        assert sim.step_count == 0 and not v.playing  # starts paused at t = 0
        v.set_playing(True)
        wait_for(lambda: not v.playing, timeout=60, what="the pause at t_end")
    finally:
        v.stop()
    assert sim.step_count == plain.step_count and sim.t == plain.t == pytest.approx(0.3, abs=1e-12)
    for get in ("positions", "velocities", "densities"):
        np.testing.assert_array_equal(getattr(sim, get)(), getattr(plain, get)())
    a, b = read_run(tmp_path / "plain.h5"), read_run(tmp_path / "view.h5")
    np.testing.assert_array_equal(a["step"], b["step"])  # every frame of the plain run, no more
    np.testing.assert_array_equal(a["x"], b["x"])


@needs_browser
def test_starts_paused_and_pauses_at_t_end_after_every_reset(browser, viewer_of):
    """Paused at t = 0 until Play; the pause at t_end (shown in the page) holds again after Reset,
    and moves when the box is edited; the progress readout reaches t_end."""
    v = viewer_of("disk", {"t_end": 0.05}, pause_at_t=0.05)
    sim = v.sim
    page = open_page(browser, v.url)
    close_toast(page)
    wait_for(lambda: readout(page, "t") == "0" and readout(page, "steps/s") == "paused", what="paused at 0")
    assert readout(page, "t_end") == "0.05" and control(page, "pause at t").input_value() == "0.05"
    time.sleep(0.5)
    assert sim.step_count == 0 and not v.playing
    chart = page.locator(".uplot").first  # the f05 plot against t
    before = chart.screenshot()
    for k in range(2):  # the first run, then again after Reset
        page.get_by_role("button", name="Play").click()
        wait_for(lambda: sim.step_count > 0 and not v.playing, timeout=60, what="the pause at t_end")
        if k == 0:
            wait_for(lambda: chart.screenshot() != before, what="the plots drawn as the run went")
        assert (
            sim.t == pytest.approx(0.05, abs=1e-12) and sim.step_count == 49
        )  # 0.05 / 0.00104: 48 + 1 short
        wait_for(lambda: readout(page, "t") == "0.05" and readout(page, "step") == "49", what="t_end shown")
        page.get_by_role("button", name="Reset").click()
        wait_for(lambda: sim.step_count == 0, what="reset")
    box = control(page, "pause at t")
    box.fill("0.02")
    box.press("Enter")
    wait_for(lambda: v.pause_at_t == pytest.approx(0.02), what="the new t_end in the viewer")
    page.get_by_role("button", name="Play").click()
    wait_for(lambda: sim.step_count > 0 and not v.playing, timeout=60, what="the pause at the new t_end")
    assert sim.t == pytest.approx(0.02, abs=1e-12)
    page.close()


@needs_browser
@pytest.mark.parametrize("eps", [0.0, 0.2])
def test_readout_f05_equals_check_disk(browser, viewer_of, device, eps):
    """`sphwarp run disk --view` paused at t = 1.04: the readout's f05 is `sphwarp check disk`'s."""
    from sphwarp.experiments.checks import disk

    v = viewer_of("disk", {"eps": eps}, pause_at_t=1.04)
    page = open_page(browser, v.url)
    close_toast(page)
    page.get_by_role("button", name="Play").click()
    wait_for(lambda: v.sim.step_count > 0 and not v.playing, timeout=90, what="the pause at t = 1.04")
    wait_for(lambda: readout(page, "t") == "1.04", what="t = 1.04 shown")
    expected = disk({"eps": eps}, device=device)["f05_t1.04"]
    wait_for(lambda: readout(page, "f05") == f"{expected:.4f}", what=f"f05 = {expected:.4f} (check disk)")
    page.close()


@needs_browser
def test_blow_up_banner_disables_play(browser, viewer_of, capfd):
    """dt 50x the disk's (as --set dt=0.05 --unsafe-dt): a banner naming what exceeded its bound
    and the time step against its bound, one line on stderr, Play and Step off until Reset."""
    v = viewer_of("disk", {"dt": 0.05})
    page = open_page(browser, v.url)
    close_toast(page)
    page.get_by_role("button", name="Play").click()
    banner = page.locator("[data-error-banner]")
    banner.wait_for(timeout=30_000)
    text = banner.inner_text()
    assert "blow-up" in text and "time step too large (dt = 0.05 >" in text and "Reset to continue" in text
    play = page.get_by_role("button", name="Reset to continue")
    wait_for(lambda: play.is_disabled(), what="Play disabled")
    assert page.get_by_role("button", name="Step").is_disabled()
    lines = [ln for ln in capfd.readouterr().err.splitlines() if ln.startswith("sphwarp viewer:")]
    assert len(lines) == 1 and "blow-up" in lines[0]
    s = v.sim.step_count
    v.set_playing(True)  # refused from Python as well
    time.sleep(0.3)
    assert not v.playing and v.sim.step_count == s
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_for(lambda: page.get_by_role("button", name="Play").is_enabled(), what="Play again after Reset")
    assert banner.count() == 0 or not banner.is_visible()
    page.close()


def test_diagnosis_names_the_bound(device):
    """A speed far above the health check's bound at a dt within the stable bound: the message
    names the speed and the particle, does not blame the time step, and the viewer's diagnosis
    adds an eps far outside the paper's range."""
    from sphwarp.core.health import SimulationError
    from sphwarp.ui.live import diagnosis

    sim = Simulation.from_scene("disk", {"eps": 5.0}, device=device)
    v = sim.initial.v.copy()
    v[7] = (1e3, 0.0)
    sim.set_state(v=v)
    with pytest.raises(SimulationError) as e:
        sim.step(1)
    text = diagnosis(e.value, sim)
    assert text.startswith("blow-up: speed above") and "at particle 7," in text and e.value.particle == 7
    assert "time step too large" not in text and "within the stable bound" in text
    assert text.endswith("eps = 5 is far above the paper's 0.2-0.3 (a strong artificial repulsion)")


def project(cam, x: np.ndarray) -> np.ndarray:
    """Normalised image coordinates (-1..1 across the canvas) of points x (N, 3) seen by a viser camera."""
    p, f = np.asarray(cam.position), np.asarray(cam.look_at) - np.asarray(cam.position)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(cam.up_direction))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = x - p
    z = d @ f
    assert np.all(z > 0), "points behind the camera"
    t = np.tan(0.5 * cam.fov)
    return np.stack([(d @ r) / (z * t * cam.aspect), (d @ u) / (z * t)], axis=1)


@needs_browser
def test_camera_frames_box_tank_left_of_the_panel(browser, tmp_path, device):
    """box_tank at 1024x640: the canvas is the area left of the docked panel, and the camera (fitted
    on arrival) sees every particle; the colour bar's title names the field and its SI unit."""
    from sphwarp.io import HDF5Writer
    from sphwarp.ui.display import pad3
    from sphwarp.ui.viewer import ReplayViewer

    sim = Simulation.from_scene("box_tank", device=device)
    path = tmp_path / "tank.h5"
    with HDF5Writer(path, sim) as w:
        w.write()
    v = ReplayViewer(path, port=0).start()
    try:
        page = browser.new_page(viewport={"width": 1024, "height": 640})
        page.goto(v.url)
        canvas = page.locator("canvas").first
        canvas.wait_for(timeout=20_000)
        title = page.locator("[data-colorbar-title]")
        wait_for(lambda: title.count() and title.inner_text(), what="the colour bar")
        assert title.inner_text() == "pressure p [Pa]"
        (client,) = wait_for(lambda: list(v.server.get_clients().values()), what="the tab")
        cam = client.camera
        wait_for(lambda: cam.update_timestamp and abs(cam.position[2] - cam.look_at[2]) > 0, what="camera")
        box = wait_for(lambda: canvas.bounding_box(), what="the canvas size")
        panel = page.get_by_text("colour by", exact=True).bounding_box()
        assert box["x"] + box["width"] <= panel["x"] + 1  # the canvas ends where the panel starts
        wait_for(lambda: abs(cam.aspect - box["width"] / box["height"]) < 0.01, what="the tab's canvas size")
        uv = project(cam, pad3(sim.positions()))
        assert np.abs(uv).max() <= 1.0  # every particle inside the frame
        assert np.abs(uv).max() > 0.7  # and the scene fills it
        # range boxes: off under auto (showing its range), min < max enforced once they are on
        lo_box, hi_box = control(page, "range min"), control(page, "range max")
        (tab,) = v.tabs.values()
        assert lo_box.is_disabled() and float(lo_box.input_value()) == pytest.approx(tab._range[0], rel=1e-3)
        page.get_by_role("checkbox", name="auto range").uncheck()
        wait_for(lambda: lo_box.is_enabled(), what="range boxes on")
        shown = tab._range
        hi_box.fill(f"{shown[0] - 1.0:g}")
        hi_box.press("Enter")
        wait_for(
            lambda: float(hi_box.input_value()) == pytest.approx(shown[1], rel=1e-6), what="max < min refused"
        )
        assert tab._valid_range == shown
        page.close()
    finally:
        v.stop()


def _port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_display_process_ends_with_the_viewer(viewer_of):
    """The server lives in a display process: stop() ends it, and so does the viewer's death (no
    orphan keeps the port)."""
    v = viewer_of("disk", playing=False)
    assert v._proc.poll() is None and _port_open(v.port)
    v.stop()
    assert v._proc.poll() is not None and not _port_open(v.port)
    cmd = [sys.executable, "-m", "sphwarp", "view", "disk", "--port", "0", "--fps", "4", "--device", "cpu"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        while not line.startswith("sphwarp viewer:"):
            line = proc.stdout.readline()
            assert line, "the viewer ended early"
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        assert _port_open(port)
    finally:
        proc.kill()
        proc.wait()
    wait_for(lambda: not _port_open(port), timeout=10, what="the display process to end with its viewer")


def test_sigint_leaves_valid_file(tmp_path):
    """`sphwarp run disk --view --out F` then Ctrl-C: exit 130 and a readable file."""
    from sphwarp.io import read_run

    out = tmp_path / "v.h5"
    cmd = [sys.executable, "-m", "sphwarp", "run", "disk", "--view", "--port", "0", "--out", str(out)]
    cmd += ["--every", "20", "--device", "cpu", "--play"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    try:
        lines = []
        end = time.perf_counter() + 60
        while time.perf_counter() < end and not (lines and lines[-1].startswith("sphwarp viewer:")):
            lines.append(proc.stdout.readline())
            assert lines[-1], "".join(lines)  # the process ended early
        assert "http://127.0.0.1:" in lines[-1], "".join(lines)
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "wrote" in err
    run = read_run(out)
    assert len(run["t"]) >= 2 and run["x"].shape[1:] == (1976, 2)
    assert np.all(np.diff(run["step"]) > 0)
    assert not [p for p in out.parent.iterdir() if p.name.endswith((".part", ".lock"))]


@needs_browser
def test_replay_shows_frames_in_order(browser, tmp_path, device):
    from sphwarp.io import HDF5Writer
    from sphwarp.ui.viewer import ReplayViewer

    sim = Simulation.from_scene("disk", device=device)
    path = tmp_path / "r.h5"
    with HDF5Writer(path, sim) as w:
        sim.run(steps=60, every=10, callback=w.write)
    from sphwarp.io import read_run

    run = read_run(path)
    t_file = run["t"]
    assert len(t_file) == 7
    v = ReplayViewer(path, port=0, fps=8).start()
    try:
        page = open_page(browser, v.url)
        close_toast(page)
        wait_for(lambda: readout(page, "frame") == "0 / 6", what="first frame")
        assert float(readout(page, "t")) == pytest.approx(t_file[0], abs=1e-6)
        # the slider by keyboard: one frame per ArrowRight
        control(page, "frame").get_by_role("slider").focus()
        for k in (1, 2):
            page.keyboard.press("ArrowRight")
            wait_for(lambda k=k: readout(page, "frame") == f"{k} / 6", what=f"frame {k}")
            assert float(readout(page, "t")) == pytest.approx(t_file[k], rel=1e-5)
            (tab,) = v.tabs.values()
            np.testing.assert_array_equal(tab.cloud.points[:, :2], run["x"][k])
        # play: every later frame shown, in order, to the last
        seen = []
        page.get_by_role("button", name="Play").click()

        def done():
            f = readout(page, "frame")
            if not seen or seen[-1] != f:
                seen.append(f)
            return f == "6 / 6"

        wait_for(done, what="playing to the last frame")
        idx = [int(s.split("/")[0]) for s in seen]
        assert idx == sorted(idx) and idx[-1] == 6
        assert v.shown == list(range(7))  # the server sent each frame once, in order
        assert float(readout(page, "t")) == pytest.approx(t_file[-1], rel=1e-5)
        # a click on the disk's centre shows a particle's fields; a drag does not tilt the 2D view
        page.mouse.click(470, 400)
        wait_for(lambda: page.locator('[data-picked="particle"]').count(), what="the picked particle")
        (tab,) = v.tabs.values()
        k = int(page.locator('[data-picked="particle"]').inner_text())
        assert page.locator('[data-picked="rho"]').inner_text() == f"{run['rho'][-1][k]:.4g}"
        page.mouse.move(400, 400)
        page.mouse.down()
        page.mouse.move(600, 250, steps=10)
        page.mouse.up()
        cam = tab.client.camera

        def along_z():
            d = np.asarray(cam.position) - np.asarray(cam.look_at)
            return abs(d[2]) >= (1 - 1e-6) * np.linalg.norm(d)

        time.sleep(0.5)
        wait_for(along_z, what="the view back along -z")
        # a second tab: its own view settings, the same frame
        page2 = open_page(browser, v.url)
        wait_for(lambda: len(v.tabs) == 2, what="the second tab's view")
        control(page, "colour by").click()
        page.get_by_role("option", name="density", exact=True).click()
        title = "[data-colorbar-title]"
        wait_for(lambda: page.locator(title).inner_text() == "density rho [non-dimensional]", what="tab 1")
        time.sleep(0.5)
        assert page2.locator(title).inner_text() == "pressure p [non-dimensional]"
        assert readout(page2, "frame") == "6 / 6"
        tab1, tab2 = v.tabs.values()
        assert tab1.field.value == "density" and tab2.field.value == "pressure"
        np.testing.assert_array_equal(tab1.cloud.points, tab2.cloud.points)
        assert not np.array_equal(tab1.cloud.colors, tab2.cloud.colors)
        page2.close()
        page.close()
    finally:
        v.stop()
