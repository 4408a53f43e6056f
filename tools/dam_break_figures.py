"""The dam break against experiment: surge front and sensor P1 (docs/dam_break.md).

    python -m sphwarp check dam_break --set resolution=R --json > out/dam_break/res_R.json  # each R
    python -m sphwarp check martin_moyce --set resolution=R --json > out/dam_break/mm_R.json  # each R
    python tools/dam_break_figures.py out/dam_break/*.json [--out docs/dam_break.png]

Plots from the checks' JSON (both eps per file): (a) the 2H x H column's front Z = x / a against
T = t sqrt(g/H) with Martin & Moyce 1952, (b) P1's P / (rho g H) against t sqrt(g/H) with Buchner
2002, every resolution, and, where martin_moyce runs are given, (c) the front of Martin & Moyce's
own column (a x 2a) against their data over its whole range; prints the measures of each run as a
Markdown table (and, for Martin & Moyce's column, its error point by point, late slope and best time
shift). Colour: the resolution (the legend names the device); style: the walls, and on P1's panels
(one per wall treatment) dotted for a sensor not at 0.2 H (``probe_y``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from sphwarp.analysis.dam_break import front_error, running_mean  # noqa: E402
from sphwarp.experiments.dam_break import (  # noqa: E402
    FRONT_T0,
    buchner_setup,
    experiment,
    measures,
    reference,
)

PLOT_SMOOTH = 0.2  # the plotted P1's running mean (the measures use a shorter one)
SENSOR_Y = 0.2  # P1's centre / H in files that do not record it (the scene's default)
SLOPE_SPAN = (5.0, 9.24)  # T over which the late front speed dZ/dT of Martin & Moyce's column is fitted
EARLY, LATE = (0, 1, 2, 3, 4), (7, 9, 11, 13, 14)  # Martin & Moyce's points tabulated, early and late

COLUMNS = (
    ("front_err_max", "front max err", "{:.1%}"),
    ("front_err_mean", "front mean err", "{:.1%}"),
    ("front_t_wall", "front at wall", "{:.2f}"),
    ("p1_arrival", "P1 arrival", "{:.2f}"),
    ("p1_peak1", "1st peak", "{:.2f}"),
    ("p1_t_peak1", "at", "{:.2f}"),
    ("p1_plateau", "plateau", "{:.3f}"),
    ("d_plateau", "plateau err", "{:+.1%}"),
    ("p1_plateau_clipped", "plateau, P < 0 as 0", "{:.3f}"),
    ("p1_peak2", "2nd peak", "{:.2f}"),
    ("p1_t_peak2", "at", "{:.2f}"),
    ("escaped", "escaped", "{}"),
    ("wall_s", "wall s", "{:.0f}"),
)


def _fmt(fmt: str, v) -> str:
    return "-" if v is None else fmt.format(v)


def sensor(r: dict) -> float | None:
    """P1's centre / H of a run in Buchner's set-up (None: no sensor, Martin & Moyce's column)."""
    return None if r.get("scene") == "martin_moyce" else r.get("probe_y", SENSOR_Y)


def device(r: dict) -> str:
    """A run's device, short: ``CPU`` (also where the file does not say) or the GPU's model."""
    d = str(r.get("device", "cpu"))
    return "CPU" if d.lower().startswith("cpu") else d.replace("NVIDIA ", "").split()[0]


def style(r: dict, p1: bool = False) -> str:
    """Line style: by wall (adami solid, dynamic dashed), eps > 0 dash-dot, and on P1's panels a
    sensor away from 0.2 H dotted."""
    if r["eps"] > 0:
        return "-."
    if p1 and abs(sensor(r) - SENSOR_Y) > 1e-9:
        return ":"
    return "-" if r.get("wall", "dynamic") == "adami" else "--"


def legend(ax, runs: list[dict], colours: dict, data, styles: list[tuple[str, str]]) -> None:
    """One entry per resolution (its colour, with the devices that ran it), then the styles."""
    devices: dict = {}
    for r in runs:
        devices.setdefault(r["resolution"], []).append(device(r))
    handles = [data]
    for res in sorted(devices):
        names = ", ".join(dict.fromkeys(devices[res]))
        handles.append(Line2D([], [], color=colours[res], lw=2.0, label=f"H/Δp = {res} ({names})"))
    handles += [Line2D([], [], ls=ls, color="0.3", lw=1.2, label=text) for ls, text in styles]
    ax.legend(handles=handles, fontsize=7)


def wall_styles(runs: list[dict]) -> list[tuple[str, str]]:
    walls = {r.get("wall", "dynamic") for r in runs if r["eps"] == 0}
    out = [(ls, f"ε = 0, {w} walls") for w, ls in (("adami", "-"), ("dynamic", "--")) if w in walls]
    return out + ([("-.", "ε = 0.2, dynamic walls")] if any(r["eps"] > 0 for r in runs) else [])


def fronts(runs: list[dict]) -> list[dict]:
    """One run per front: runs that differ only in the sensor (or device) give the same front."""
    seen, out = set(), []
    for r in sorted(runs, key=lambda r: abs((sensor(r) or SENSOR_Y) - SENSOR_Y)):
        key = (r.get("scene"), r["resolution"], r["eps"], r.get("wall", "dynamic"))
        if key not in seen:
            seen.add(key)
            out.append(r)
    return sorted(out, key=lambda r: (r["resolution"], r["eps"], r.get("wall", "dynamic")))


def own_column(r: dict, mm: np.ndarray) -> dict:
    """Martin & Moyce's own column: the front's signed error at each of their points from T = 0.5,
    the late slope dZ/dT over :data:`SLOPE_SPAN` (theirs 1.70), and the shift of the time origin
    0 <= dT <= 0.6 that makes the largest error smallest (a diagnostic only)."""
    T, Z = np.array(r["series"]["T_mm"]), np.array(r["series"]["front_Z"])
    compared = T >= FRONT_T0  # (as the check's measures compare it)
    err = front_error(T[compared], Z[compared], mm[:, 0], mm[:, 1], r["Z_wall"])["signed"]
    sel = (mm[:, 0] >= 0.5) & (mm[:, 0] <= T[-1])
    t_ref, z_ref = mm[sel, 0], mm[sel, 1]
    late = (T >= SLOPE_SPAN[0]) & (T <= SLOPE_SPAN[1])
    slope = float(np.polyfit(T[late], Z[late], 1)[0]) if T[-1] >= SLOPE_SPAN[1] else None
    shifts = np.arange(0.0, 0.6, 0.01)
    worst = [np.max(np.abs(np.interp(t_ref - d, T, Z) - z_ref) / z_ref) for d in shifts]
    i = int(np.argmin(worst))
    return {"err": err, "slope": slope, "shift": float(shifts[i]), "shift_max": float(worst[i])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", help="JSON of `sphwarp check dam_break --json`")
    ap.add_argument("--out", default="docs/dam_break.png")
    args = ap.parse_args(argv)
    runs = [r for f in args.files for r in json.loads(Path(f).read_text())["runs"]]
    for r in runs:  # every run measured by the current definitions, from its series
        z_wall = r.get("Z_wall", (5.366 * 0.6 - r["dp"]) / 1.2)  # older files: the scene's tank
        r.update(
            measures(
                r["series"], z_wall, buchner_setup(r.get("column_width", 2.0), r.get("tank_length", 5.366))
            )
        )
    runs.sort(
        key=lambda r: (
            r.get("scene", "dam_break"),
            r["resolution"],
            r["eps"],
            r.get("wall", "dynamic"),
            -(sensor(r) or 0.0),
        )
    )
    own = [r for r in runs if r.get("scene") == "martin_moyce"]
    runs = [r for r in runs if r.get("scene") != "martin_moyce"]
    resolutions = sorted({r["resolution"] for r in runs + own})
    colours = dict(zip(resolutions, plt.cm.viridis(np.linspace(0.0, 0.9, len(resolutions))), strict=False))
    p1_walls = [
        w for w in ("adami", "dynamic") if any(r.get("wall", "dynamic") == w and r["eps"] == 0 for r in runs)
    ]
    panels = (1 + len(p1_walls) if runs else 0) + (1 if own else 0)
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 4.4), squeeze=False)
    axes = axes[0]
    mm, bu = reference("martin_moyce_1952"), reference("buchner_2002_p1")
    if own:
        c = axes[-1]
        data = c.plot(mm[:, 0], mm[:, 1], "k^", ms=5, label="Martin & Moyce 1952 (n² = 2)")[0]
        ritter = np.array([0.0, 9.5])  # the frictionless shallow-water front, 2 sqrt(g 2a) from x = a
        c.plot(ritter, 1.0 + 2.0 * ritter, ":", color="0.5", lw=1.0)
        for r in fronts(own):
            s = r["series"]
            c.plot(s["T_mm"], s["front_Z"], style(r), color=colours[r["resolution"]], lw=1.2)
        c.set(xlim=(0, 9.5), ylim=(1, 14.5), xlabel="T = t √(2g/a)", ylabel="Z = x / a  (a = H/2)")
        c.set_title(f"({chr(ord('a') + panels - 1)}) Martin & Moyce's own column, a × 2a", fontsize=10)
        styles = [*wall_styles(own), (":", "Ritter 1892: Z = 1 + 2T")]
        legend(c, own, colours, data, styles)
    if runs:
        a = axes[0]
        data = a.plot(mm[:, 0], mm[:, 1], "k^", ms=5, label="Martin & Moyce 1952 (n² = 2)")[0]
        for r in fronts(runs):
            s = r["series"]
            a.plot(s["tau"], s["front_Z"], style(r), color=colours[r["resolution"]], lw=1.2)
        a.axhline(max(r.get("Z_wall", 5.366 / 2.0) for r in runs), color="0.6", lw=0.8)  # the finest
        a.set(xlim=(0, 3.2), ylim=(1, 3.1), xlabel="T = t √(2g/a) = t √(g/H)", ylabel="Z = x / a  (a = 2H)")
        a.set_title("(a) surge front (grey: the far wall)", fontsize=10)
        legend(a, fronts(runs), colours, data, wall_styles(runs))
        for i, wall in enumerate(p1_walls):
            b = axes[1 + i]
            data = b.plot(bu[:, 0], bu[:, 1], "k^", ms=3, label="Buchner 2002")[0]
            mine = [r for r in runs if r.get("wall", "dynamic") == wall and r["eps"] == 0]
            for r in mine:  # (eps > 0: its P1 is the EOS's floor, off the panel: front only)
                s = r["series"]
                tau, p = np.array(s["tau"]), np.array(s["p1_raw" if "p1_raw" in s else "p1"])
                k = max(1, int(round(PLOT_SMOOTH / np.median(np.diff(tau))))) | 1
                b.plot(tau, running_mean(p, k), style(r, p1=True), color=colours[r["resolution"]], lw=1.0)
            b.set(xlim=(1.5, 7.3), ylim=(-0.6, 1.6), xlabel="t √(g/H)", ylabel="P / (ρ g H)")
            b.set_title(
                f"({chr(ord('b') + i)}) sensor P1, {wall} walls, ε = 0 (running mean over {PLOT_SMOOTH:g})",
                fontsize=10,
            )
            ls = "-" if wall == "adami" else "--"
            heights = sorted({sensor(r) for r in mine}, reverse=True)
            styles = [(ls if abs(y - SENSOR_Y) < 1e-9 else ":", f"P1 at {y:g} H") for y in heights]
            legend(b, mine, colours, data, styles)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=130)
    print(f"wrote {args.out}")
    ref = experiment()
    head = ["scene", "H/dp", "ε", "wall", "sensor", "N", *(c[1] for c in COLUMNS), "device"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    refs = [_fmt(f, ref[k]) if ref.get(k) is not None else "" for k, _, f in COLUMNS]
    print("| " + " | ".join(["Buchner / M&M", "", "", "", "", "", *refs, ""]) + " |")
    for r in runs + own:
        y = sensor(r)
        cells = [
            r.get("scene", "dam_break"),
            str(r["resolution"]),
            f"{r['eps']:g}",
            r.get("wall", "dynamic"),
            "-" if y is None else f"{y:g} H",
            str(r["n"]),
            *(_fmt(f, r.get(k)) for k, _, f in COLUMNS),
            device(r),
        ]
        print("| " + " | ".join(cells) + " |")
    if own:  # Martin & Moyce's own column, point by point
        t = mm[:, 0]
        print()
        head = [
            "H/Δp",
            "wall",
            "N",
            "error at T = " + ", ".join(f"{t[i]:.2f}" for i in EARLY),
            "at T = " + ", ".join(f"{t[i]:.2f}" for i in LATE),
            "max / mean",
            "late slope",
            "best shift ΔT → max error",
            "steps",
            "wall s",
            "device",
        ]
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for r in (r for r in own if r["eps"] == 0):
            m = own_column(r, mm)
            e = m["err"]
            pts = [
                ", ".join(f"{100 * e[i]:+.1f}".replace("-", "−") for i in ix if i < len(e)) + " %"
                for ix in (EARLY, LATE)
            ]
            cells = [
                str(r["resolution"]),
                r.get("wall", "dynamic"),
                str(r["n"]),
                *pts,
                f"{100 * r['front_err_max']:.1f} / {100 * r['front_err_mean']:.1f} %",
                _fmt("{:.2f}", m["slope"]),
                f"{m['shift']:.2f} → {100 * m['shift_max']:.1f} %",
                str(r["steps"]),
                f"{r['wall_s']:.0f}",
                device(r),
            ]
            print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
