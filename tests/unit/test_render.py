"""`sphwarp render`: GIF and PNG frames from a run file, fixed camera and range, a time stamp per frame."""

from __future__ import annotations

import importlib.util

import imageio.v2 as imageio
import numpy as np
import pytest

from sphwarp import Simulation
from sphwarp.io import HDF5Writer
from sphwarp.ui.cli import main
from sphwarp.ui.colors import colormap
from sphwarp.ui.render import draw_text, text_width


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("render") / "disk.h5"
    sim = Simulation.from_scene("disk", device="cpu")
    with HDF5Writer(path, sim) as w:
        sim.run(steps=40, every=10, callback=w.write)
    return path


def test_colormap_and_font():
    c = colormap(np.array([0.0, 0.5, 1.0, -1.0, 2.0, np.nan]))
    assert c.dtype == np.uint8 and c.shape == (6, 3)
    np.testing.assert_array_equal(c[3], c[0])  # clipped
    np.testing.assert_array_equal(c[4], c[2])
    np.testing.assert_array_equal(c[5], [128, 128, 128])
    img = np.zeros((20, 60, 3), dtype=np.uint8)
    draw_text(img, "t = 1.5", 1, 1, scale=2)
    assert img.any() and text_width("t = 1.5", 2) < 60
    cols = np.nonzero(img.any(axis=(0, 2)))[0]
    assert cols.max() < 1 + text_width("t = 1.5", 2)


def test_frames_folder(run_file, tmp_path, capsys):
    out = tmp_path / "frames"
    assert main(["render", str(run_file), "--out", str(out), "--field", "density", "--size", "320"]) == 0
    files = sorted(out.glob("frame_*.png"))
    assert len(files) == 5
    imgs = [imageio.imread(f) for f in files]
    assert all(im.shape == imgs[0].shape for im in imgs) and imgs[0].shape[0] == 320
    for im in imgs:
        assert len(np.unique(im.reshape(-1, 3), axis=0)) > 10  # particles in colour, not one colour
    stamp = [im[:30, :200] for im in imgs]  # the time stamp differs from frame to frame
    assert all(not np.array_equal(a, b) for a, b in zip(stamp[:-1], stamp[1:], strict=True))
    bar = [im[40:-40, 328:344] for im in imgs]  # the colour bar is the same: fixed range
    assert all(np.array_equal(bar[0], b) for b in bar)


def test_gif(run_file, tmp_path):
    out = tmp_path / "m.gif"
    assert main(["render", str(run_file), "--out", str(out), "--field", "speed", "--fps", "5"]) == 0
    frames = imageio.mimread(out)
    assert len(frames) == 5


def test_mp4_or_clear_error(run_file, tmp_path, capsys, monkeypatch):
    out = tmp_path / "m.mp4"
    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        assert main(["render", str(run_file), "--out", str(out)]) == 0
        assert out.stat().st_size > 0
        import sphwarp.ui.render as r

        real = importlib.util.find_spec
        monkeypatch.setattr(
            r.importlib.util, "find_spec", lambda n, *a: None if n == "imageio_ffmpeg" else real(n, *a)
        )
        out = tmp_path / "m2.mp4"
    assert main(["render", str(run_file), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "imageio-ffmpeg" in err[0] and ".gif" in err[0]
    assert not out.exists()


def test_bad_inputs(tmp_path, capsys):
    assert main(["render", str(tmp_path / "none.h5"), "--out", str(tmp_path / "m.gif")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_stress_field_for_solids(tmp_path):
    """Colour by stress: the equivalent stress of a solid's S; a fluid file refuses it in one line."""
    from sphwarp import Simulation
    from sphwarp.analysis.fields import equivalent_stress, field_values
    from sphwarp.io import HDF5Writer
    from sphwarp.ui.cli import main

    S = np.zeros((2, 2, 2))
    S[0, 0, 1] = S[0, 1, 0] = 1.0  # pure shear: sqrt(3/2 * 2) = sqrt(3)
    S[1, 0, 0], S[1, 1, 1] = 1.0, -1.0  # S^zz = 0: sqrt(3/2 * 2)
    np.testing.assert_allclose(equivalent_stress(S), [np.sqrt(3.0), np.sqrt(3.0)])
    with pytest.raises(ValueError, match="solid"):
        field_values("stress", np.ones(2), np.ones(2), np.zeros((2, 2)))
    sim = Simulation.from_scene("rings", {}, device="cpu")
    run = tmp_path / "rings.h5"
    with HDF5Writer(run, sim) as w:
        sim.run(steps=20, every=10, callback=w.write)
    gif = tmp_path / "stress.gif"
    assert main(["render", str(run), "--out", str(gif), "--field", "stress", "--size", "200"]) == 0
    assert gif.stat().st_size > 0
    fluid = tmp_path / "disk.h5"
    assert main(["run", "disk", "--steps", "2", "--out", str(fluid)]) == 0
    assert main(["render", str(fluid), "--out", str(tmp_path / "x.gif"), "--field", "stress"]) == 2


def test_bar_label_and_time_stamp(run_file, tmp_path):
    """The field's name and unit above the bar and the time stamp are drawn (text pixels where a
    frame rendered without labels has none)."""
    from sphwarp.ui.render import field_label, render_file

    assert field_label("pressure", "SI: m, s, kg") == ("pressure p", "[Pa]")
    assert field_label("density", "non-dimensional (rho0 = 1)")[1] == "[non-dimensional]"
    a, b = tmp_path / "with", tmp_path / "without"
    render_file(run_file, a, field="pressure", size=320)
    render_file(run_file, b, field="pressure", size=320, labels=False)
    im_a, im_b = (imageio.imread(p / "frame_00001.png") for p in (a, b))
    assert im_a.shape == im_b.shape
    head_a, head_b = im_a[:46, 320:], im_b[:46, 320:]  # the label above the bar
    assert (head_a.max(axis=2) > 200).sum() > 50 and not (head_b.max(axis=2) > 200).any()
    stamp_a, stamp_b = im_a[:40, :200], im_b[:40, :200]
    assert (stamp_a.max(axis=2) > 200).sum() > 50 and not np.array_equal(stamp_a, stamp_b)
    np.testing.assert_array_equal(im_a[48:-30, 328:344], im_b[48:-30, 328:344])  # the same bar


def test_render_force_rule(run_file, tmp_path, capsys):
    """Like run: an existing movie (or frame files in a folder) is replaced only with --force."""
    gif = tmp_path / "m.gif"
    gif.write_bytes(b"precious")
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "frame_00000.png").write_bytes(b"precious")
    for out in (gif, frames):
        capsys.readouterr()
        assert main(["render", str(run_file), "--out", str(out), "--size", "64"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--force" in err[0]
    assert gif.read_bytes() == b"precious" and (frames / "frame_00000.png").read_bytes() == b"precious"
    for out in (gif, frames):
        assert main(["render", str(run_file), "--out", str(out), "--size", "64", "--force"]) == 0
    assert gif.read_bytes() != b"precious" and len(list(frames.glob("frame_*.png"))) == 5
    empty = tmp_path / "empty"
    empty.mkdir()  # an empty folder is no overwrite
    assert main(["render", str(run_file), "--out", str(empty), "--size", "64"]) == 0
