"""Checkpoint/restart, blow-up detection, kill -9, and fuzzed bad input (issue: reliability)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from sphwarp import Simulation, SimulationError
from sphwarp.io import read_checkpoint, read_run, write_checkpoint
from sphwarp.ui.cli import main


def default_sigint() -> None:
    """In the child: Ctrl-C's default action, even where pytest runs as a background job (which
    starts with SIGINT ignored, and Python then installs no KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    "overrides",
    [{}, {"integrator": "leapfrog", "eps": 0.0}, {"pc_evals": 1, "xsph": True, "noise": 0.2}],
    ids=["paper_pc", "leapfrog", "pc1_xsph"],
)
def test_restart_is_bit_identical(tmp_path, overrides, device):
    """80 steps straight == 40 + checkpoint + restart + 40 (across the cell sorts of steps 25, 50 and
    75, and list rebuilds)."""
    straight = Simulation.from_scene("disk", overrides, device=device)
    straight.run(steps=80)
    first = Simulation.from_scene("disk", overrides, device=device)
    first.run(steps=40)
    ckpt = write_checkpoint(tmp_path / "c.ckpt.h5", first)
    cfg, units, arrays, scalars = read_checkpoint(ckpt)
    from sphwarp.config import config_from_dict

    resumed = Simulation(config_from_dict(cfg, units), device=device)
    resumed.restore(arrays, scalars)
    resumed.run(steps=40)
    assert resumed.step_count == 80 and resumed.t == straight.t
    for get in ("positions", "velocities", "densities", "pressures"):
        np.testing.assert_array_equal(getattr(resumed, get)(), getattr(straight, get)())


def test_cli_restart_matches_straight_run(tmp_path, capsys):
    a, b, c = (str(tmp_path / f"{k}.h5") for k in "abc")
    assert main(["run", "disk", "--steps", "80", "--out", a]) == 0
    assert main(["run", "disk", "--steps", "40", "--out", b, "--checkpoint-every", "15"]) == 0
    assert main(["run", "--restart", str(tmp_path / "b.ckpt.h5"), "--steps", "40", "--out", c]) == 0
    ra, rc = read_run(a), read_run(c)
    assert rc["step"][0] == 40 and rc["step"][-1] == 80
    for k in ("x", "v", "rho", "p"):
        np.testing.assert_array_equal(ra[k][-1], rc[k][-1])
    # the restart file is refused with a scene or --set, and a non-checkpoint file is refused
    capsys.readouterr()
    assert main(["run", "disk", "--restart", str(tmp_path / "b.ckpt.h5")]) == 2
    assert main(["run", "--restart", a]) == 2
    assert "not a sphwarp checkpoint" in capsys.readouterr().err


def test_blow_up_stops_with_exit_3_and_last_good_state(tmp_path, capsys):
    """dt 10x too large: refused without --unsafe-dt; with it, exit 3 within a few steps."""
    out = tmp_path / "boom.h5"
    args = ["run", "disk", "--set", "dt=0.0104", "--steps", "500", "--out", str(out), "--every", "1"]
    assert main(args) == 2
    assert "--unsafe-dt" in capsys.readouterr().err and not out.exists()
    assert main([*args, "--unsafe-dt"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sphwarp: blow-up:") and "time step too large" in err[-1]
    d = read_run(out)
    assert len(d["step"]) < 20, "not stopped within a few steps"
    assert np.all(np.isfinite(d["x"])) and np.all(np.isfinite(d["v"])) and np.all(np.isfinite(d["rho"]))
    assert d["step"][-1] == d["step"][-2] + 1  # the last frame is the step before the failure
    assert "blow-up" in d["attrs"]["failure"] and not d["attrs"]["complete"]
    assert d["attrs"]["status"] == "blew_up"


def test_blow_up_detection_names_the_cause(device):
    sim = Simulation.from_scene("disk", {"eps": 0.2}, device=device)
    sim.run(steps=2)
    slot = int(np.argwhere(sim.state.perm.numpy() == 17)[0][0])
    raw = sim.state.v.numpy()
    raw[slot, 0] = np.nan  # set_state refuses NaN, so write the device array directly
    sim.state.v.assign(raw)
    with pytest.raises(SimulationError, match="non-finite .* particle 17"):
        sim.check_health()
    v = sim.velocities()
    v[17] = [0.0, 0.0]
    v[17] = [50.0, 0.0]
    sim.set_state(v=v)
    with pytest.raises(SimulationError, match="speed above .* particle 17"):
        sim.check_health()
    x = sim.positions()
    x[5] = [1e3, 0.0]
    v[17] = [0.0, 0.0]
    sim.set_state(x=x, v=v)
    with pytest.raises(SimulationError, match="left the domain at particle 5"):
        sim.check_health()


def test_blow_up_detection_non_finite_stress(device):
    sim = Simulation.from_scene("rings", {"r_inner": 0.5, "r_outer": 1.0}, device=device)
    sim.run(steps=1)
    sim.check_health()
    raw = sim.state.S.numpy()
    raw[3, 0, 1] = np.inf  # on the device, never copied to the host by the check
    sim.state.S.assign(raw)
    with pytest.raises(SimulationError, match="non-finite stress S"):
        sim.check_health()


def test_kill_9_leaves_a_checkpoint_that_restarts(tmp_path):
    out = tmp_path / "long.h5"
    ckpt = tmp_path / "long.ckpt.h5"
    cmd = [sys.executable, "-m", "sphwarp", "run", "disk", "--steps", "100000", "--out", str(out)]
    proc = subprocess.Popen([*cmd, "--checkpoint-every", "20"], stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and not ckpt.exists():
        time.sleep(0.2)
    time.sleep(1.0)  # let it overwrite the checkpoint a few times
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert ckpt.exists(), "no checkpoint written"
    with h5py.File(ckpt, "r") as f:
        step = int(f["state"].attrs["step_count"])
    assert step > 0 and step % 20 == 0
    new = tmp_path / "resumed.h5"
    assert main(["run", "--restart", str(ckpt), "--steps", "5", "--out", str(new)]) == 0
    assert list(read_run(new)["step"]) == [step, step + 5]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_signal_mid_run_leaves_a_valid_file(tmp_path, sig):
    """A real Ctrl-C or SIGTERM to `sphwarp run`: exit 130, a readable file with the frames so far."""
    out = tmp_path / "cut.h5"
    cmd = [sys.executable, "-m", "sphwarp", "run", "disk", "--steps", "100000", "--every", "5"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(out)], stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    deadline = time.time() + 60
    frames = 0
    while time.time() < deadline and frames < 3:
        time.sleep(0.2)
        for part in tmp_path.glob(".cut.h5.*.part"):  # the writer's temporary file
            try:
                with h5py.File(part, "r", locking=False) as f:
                    frames = f["step"].shape[0]
            except (OSError, KeyError):
                pass
    assert frames >= 3, "the run did not start writing frames"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    d = read_run(out)
    assert not list(tmp_path.glob("*.part")) and not list(tmp_path.glob("*.lock"))
    assert d["attrs"]["interrupted"] and not d["attrs"]["complete"]
    assert len(d["t"]) >= 3 and np.all(np.diff(d["step"]) > 0) and np.all(np.isfinite(d["x"]))


def test_runs_are_deterministic_on_cpu(device):
    runs = [Simulation.from_scene("disk", {"eps": 0.0, "noise": 0.1}, device=device) for _ in range(2)]
    for s in runs:
        s.run(steps=150)
    np.testing.assert_array_equal(runs[0].positions(), runs[1].positions())
    np.testing.assert_array_equal(runs[0].densities(), runs[1].densities())
