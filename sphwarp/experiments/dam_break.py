"""`sphwarp check dam_break` and `sphwarp check martin_moyce`: the surge front against Martin &
Moyce 1952 and, in Buchner's set-up (the column 2H x H in the 5.366 H tank), the pressure at
sensor P1 against Buchner 2002 (data and scalings: sphwarp/experiments/data/README.md; results:
docs/dam_break.md)."""

from __future__ import annotations

import math
from collections.abc import Callable
from importlib import resources

import numpy as np

from sphwarp.analysis import dam_break as db
from sphwarp.experiments import runner
from sphwarp.experiments.output import device_name
from sphwarp.scenes.dam_break import tank
from sphwarp.simulation import Simulation

SAMPLE = 0.01  # the sampling interval in t sqrt(g/H)
SMOOTH = 0.05  # the running mean (in t sqrt(g/H)) over which P1's peaks are found
FRONT_T0 = 0.5  # the front is compared from here on (the reference's first point is at T = 0.83)


def reference(name: str) -> np.ndarray:
    """A data set of sphwarp/experiments/data (``martin_moyce_1952`` or ``buchner_2002_p1``): the
    array (N, 2) of its two columns."""
    text = resources.files("sphwarp.experiments").joinpath(f"data/{name}.csv").read_text()
    rows = [line for line in text.splitlines() if line and not line.startswith("#")][1:]
    return np.array([[float(v) for v in line.split(",")] for line in rows])


def experiment() -> dict:
    """The measures of the two experiments, as :func:`dam_break` reports its own."""
    buchner = reference("buchner_2002_p1")
    marks = db.pressure_landmarks(buchner[:, 0], buchner[:, 1])
    return {f"p1_{k}": v for k, v in marks.items()}


def buchner_setup(column_width: float, tank_length: float) -> bool:
    """Whether the tank is Buchner's (column 2H x H, tank 5.366 H): his P1 applies only there."""
    return abs(column_width - 2.0) < 1e-9 and abs(tank_length - 5.366) < 1e-9


def dam_break(
    overrides: dict | None = None,
    device: str | None = None,
    progress: Callable | None = None,
    out: str | None = None,
    scene: str = "dam_break",
) -> dict:
    """Run a scene of the dam-break builder (``dam_break``, ``martin_moyce``) to t_end sampling
    every :data:`SAMPLE` in t sqrt(g/H): the front x(t) and P1's pressure; their measures against
    the experiments (``out``: also an HDF5 run file, a frame each 0.1 in t sqrt(g/H)). Each run
    records its device and, in Buchner's set-up, P1's height and extent (``probe_y``,
    ``probe_size``, / H)."""
    sim = runner.simulation(scene, overrides, device)
    c = sim.config
    H, g = c.height, abs(c.g[1])
    width, length, _ = tank(c)
    scale_t, scale_p = math.sqrt(g / H), c.rho0 * g * H
    # Martin & Moyce's time T = n t sqrt(g/a) = t sqrt(2g/a) of their n^2 = 2 column, the scaling
    # SPH codes use for any column (for the 2H x H one, T = t sqrt(g/H)); a = the column's width
    scale_mm = math.sqrt(2.0 * g / width)
    y_lo = (c.probe_y - 0.5 * c.probe_size) * H
    y_hi = (c.probe_y + 0.5 * c.probe_size) * H
    points = max(5, math.ceil(c.probe_size * H / c.dp))
    body = sim.body
    series: dict = {"tau": [], "T_mm": [], "front_Z": [], "p1": [], "p1_clipped": []}
    writer = runner.writer(sim, out)
    m = sim.masses()

    def record(s: Simulation) -> None:
        x = s.positions()
        args = (x, s.pressures(), s.densities(), m, body, length, y_lo, y_hi, s.h, points)
        series["tau"].append(s.t * scale_t)
        series["T_mm"].append(s.t * scale_mm)
        series["front_Z"].append(db.front(x, body) / width)
        series["p1"].append(db.sensor_pressure(*args) / scale_p)
        series["p1_clipped"].append(db.sensor_pressure(*args, clip=True) / scale_p)
        if writer is not None and len(series["tau"]) % 10 == 1:
            writer.write(s)

    record(sim)
    wall = runner.run(sim, interval=SAMPLE / scale_t, observe=record, progress=progress, out=writer).wall_s
    res: dict = {"eps": c.eps, "resolution": c.resolution, "wall": c.wall, "dp": c.dp, "n": sim.n}
    res.update(scene=scene, column_width=c.column_width, tank_length=c.tank_length)
    res["steps"] = sim.step_count
    res["device"] = device_name(sim.device)
    if buchner_setup(c.column_width, c.tank_length):  # what P1 measured: its centre and extent / H
        res.update(probe_y=c.probe_y, probe_size=c.probe_size)
    res.update(wall_s=wall, ms_per_step=1e3 * wall / max(sim.step_count, 1))
    x = sim.positions()
    fluid = body == 0
    tol = 0.5 * c.dp
    res["escaped"] = int(np.sum((x[fluid, 0] < -tol) | (x[fluid, 0] > length + tol) | (x[fluid, 1] < -tol)))
    res["Z_wall"] = (length - c.dp) / width  # the front's Z where it reaches the far wall
    res["series"] = {k: [float(v) for v in series[k]] for k in series}
    res.update(measures(res["series"], res["Z_wall"], buchner_setup(c.column_width, c.tank_length)))
    return res


def measures(series: dict, z_wall: float, buchner: bool = True) -> dict:
    """The front's and P1's measures from a run's series (tau, T_mm, front_Z, p1 and p1_clipped;
    files without T_mm are of the 2H x H column, T_mm = tau; in files written before the sensor's
    pressure kept its sign, p1 was the clipped series and p1_raw the signed one) against the
    experiments; P1 against Buchner's only where ``buchner`` (his set-up)."""
    tau, Z = np.array(series["tau"]), np.array(series["front_Z"])
    T = np.array(series.get("T_mm", series["tau"]))
    signed, clipped = ("p1_raw", "p1") if "p1_raw" in series else ("p1", "p1_clipped")
    p1 = np.array(series[signed])
    res: dict = {}
    mm = reference("martin_moyce_1952")
    before = T <= (T[np.argmax(Z >= z_wall)] if np.any(Z >= z_wall) else T[-1])
    res["front_monotone"] = int(bool(np.all(np.diff(Z[before]) >= -1e-6)))
    late = T >= FRONT_T0
    err = db.front_error(T[late], Z[late], mm[:, 0], mm[:, 1], z_wall)
    res.update(front_err_max=err["max"], front_err_mean=err["mean"], front_points=err["points"])
    res["front_t_wall"] = err["t_wall"]
    if not buchner:
        return res
    res.update({f"p1_{k}": v for k, v in db.pressure_landmarks(tau, p1, smooth=SMOOTH).items()})
    if clipped in series:
        res["p1_plateau_clipped"] = db.pressure_landmarks(tau, np.array(series[clipped]))["plateau"]
    ref = experiment()
    for k in ("arrival", "t_peak2"):
        if res[f"p1_{k}"] is not None:
            res[f"d_{k}"] = res[f"p1_{k}"] - ref[f"p1_{k}"]
    if res["p1_plateau"] is not None:
        res["d_plateau"] = (res["p1_plateau"] - ref["p1_plateau"]) / ref["p1_plateau"]
    return res
