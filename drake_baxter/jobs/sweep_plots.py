"""A sweep's outputs: ``sweep.csv``, the heatmaps and ``diagram_model.png``."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import numpy as np

from drake_baxter.analysis.rate_loop_analysis import (
    analytic_loop_delay_s,
    diagram_loop_arguments,
    diagram_spectral_radius,
    first_order_boundary_hz,
    second_order_boundary_hz,
)
from drake_baxter.jobs.fixes import FIXES, sweep_scenario
from drake_baxter.jobs.sweep_grid import ROW_FIELDS
from drake_baxter.outputs import atomic_path, write_text
from drake_baxter.scenario import Scenario

__all__ = ["plot_diagram_model", "plot_heatmaps", "write_csv"]


def write_csv(path: Path, rows: list[dict]) -> None:
    """sweep.csv: a header of ROW_FIELDS, a line per row."""
    stream = io.StringIO(newline="")
    writer = csv.DictWriter(stream, fieldnames=ROW_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    write_text(path, stream.getvalue())


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges on a log axis: geometric midpoints, extended by half a step at the ends."""
    if values.size == 1:
        return np.array([values[0] / 1.5, values[0] * 1.5])
    logs = np.log(values)
    mid = 0.5 * (logs[1:] + logs[:-1])
    return np.exp(np.concatenate([[2 * logs[0] - mid[0]], mid, [2 * logs[-1] - mid[-1]]]))


def plot_heatmaps(rows: list[dict], base_scenario: Scenario, taus: dict, out_dir: Path) -> list[Path]:
    """One PNG per (fix, delay, servo bandwidth): oscillation index over haptic x robot rate, with the boundaries.

    Cells: colour = oscillation index (0 to 1); text V = vibrating, D = diverged,
    E = failed run; a cyan circle = the one-joint analysis predicts instability for that cell,
    a pink square around it = the diagram model (:func:`diagram_stable`) does.
    Measured-feedback panels carry two boundaries in planner-rate terms (stable to their
    left): the one-joint model's averaged boundary with the identified first-order lag
    (``taus``: bandwidth -> lag [s]), and :func:`second_order_boundary_hz` with the cell's
    servo; own-command panels are analytically stable everywhere. File names are
    ``heatmap_{fix}_delay{ms}ms.png``, with ``_servo{w}`` before ``.png`` when the sweep has
    several servo bandwidths.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    combos = sorted(
        {(row["fix"], row["delay_ms"], row["servo_rad_s"]) for row in rows},
        key=lambda c: (FIXES.index(c[0]), c[1], c[2]),
    )
    several_servos = len({c[2] for c in combos}) > 1
    for fix, delay, servo in combos:
        tau = taus[servo]
        cells = [r for r in rows if r["fix"] == fix and r["delay_ms"] == delay and r["servo_rad_s"] == servo]
        hs = np.array(sorted({r["haptic_hz"] for r in cells}))
        rs = np.array(sorted({r["robot_hz"] for r in cells}))
        grid = np.full((rs.size, hs.size), np.nan)
        fig, ax = plt.subplots(figsize=(6.4, 5.4))
        for r in cells:
            i, j = int(np.searchsorted(rs, r["robot_hz"])), int(np.searchsorted(hs, r["haptic_hz"]))
            grid[i, j] = r["oscillation_index"]
        mesh = ax.pcolormesh(
            _edges(hs), _edges(rs), np.ma.masked_invalid(grid), cmap="magma_r", vmin=0.0, vmax=1.0, shading="flat"
        )
        for r in cells:
            label = "E" if r["error"] else ("D" if r["diverged"] else ("V" if r["vibrating"] else ""))
            if label:
                ax.text(
                    r["haptic_hz"],
                    r["robot_hz"],
                    label,
                    ha="center",
                    va="center",
                    fontsize=10,
                    color="tab:blue" if label == "E" else "white" if r["oscillation_index"] > 0.5 else "black",
                )
            if r["analytic_stable"] is False:
                ax.plot(r["haptic_hz"], r["robot_hz"], "o", ms=16, mfc="none", mec="tab:cyan", mew=1.5)
            if r["diagram_stable"] is False:
                ax.plot(r["haptic_hz"], r["robot_hz"], "s", ms=24, mfc="none", mec="tab:pink", mew=1.5)
        if fix in ("none", "rate_match"):
            f_r = np.geomspace(_edges(rs)[0], _edges(rs)[-1], 60)
            probe = dataclasses.replace(
                base_scenario,
                command_link=dataclasses.replace(base_scenario.command_link, delay_s=delay / 1000.0),
                feedback_link=dataclasses.replace(base_scenario.feedback_link, delay_s=delay / 1000.0),
            )
            boundary, boundary2 = [], []
            for rate in f_r:
                probe = dataclasses.replace(probe, robot=dataclasses.replace(probe.robot, command_rate_hz=rate))
                boundary.append(first_order_boundary_hz(rate, analytic_loop_delay_s(probe), tau))
                boundary2.append(second_order_boundary_hz(rate, analytic_loop_delay_s(probe), servo))
            ax.plot(boundary, f_r, "c--", lw=2, label="one-joint model, first-order lag (planner rate)")
            ax.plot(boundary2, f_r, "g:", lw=2, label="second-order servo, continuous approx.")
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=8, ncol=1)
            x_lo = min(_edges(hs)[0], 0.8 * min(boundary + boundary2))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(x_lo if fix in ("none", "rate_match") else _edges(hs)[0], _edges(hs)[-1])
        ax.set_ylim(_edges(rs)[0], _edges(rs)[-1])
        left = ax.get_xlim()[0]
        ticks = [t for t in (1.0, 2.0, 5.0, 10.0, 20.0) if left < t < _edges(hs)[0]] + list(hs)
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.set_yticks(rs, [f"{r:g}" for r in rs])
        ax.minorticks_off()
        ax.set_xlabel("haptic rate [Hz]")
        ax.set_ylabel("robot command rate [Hz]")
        ax.set_title(
            f"fix={fix}, one-way delay {delay:g} ms, servo {servo:g} rad/s (tau={tau * 1000:.0f} ms)\n"
            "V vibrating, D diverged, E failed; predicted unstable: circle one-joint, square diagram model",
            fontsize=8,
        )
        fig.colorbar(mesh, ax=ax, label="oscillation index")
        fig.tight_layout()
        path = Path(out_dir) / (
            f"heatmap_{fix}_delay{delay:g}ms" + (f"_servo{servo:g}" if several_servos else "") + ".png"
        )
        try:
            with atomic_path(path) as temporary:
                fig.savefig(temporary, dpi=90)
        finally:
            plt.close(fig)
        paths.append(path)
    return paths


#: Planner rates [Hz] of the diagram model's curves on diagram_model.png.
_MODEL_CURVE_HZ = (1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200, 500, 1000, 2000)


#: The wirings whose planner steps from the measured angles (diagram_model.png's runs).
_MEASURED_FIXES = ("none", "rate_match", "read_compute_send")


def _growth_per_s(scenario: Scenario) -> float:
    """ln(spectral radius) per second of the diagram model (> 0: the loop grows) [1/s]."""
    arguments = diagram_loop_arguments(scenario)
    return math.log(diagram_spectral_radius(**arguments)) * arguments["f_r"]


def plot_diagram_model(rows: list[dict], base_scenario: Scenario, out_dir: Path) -> Path | None:
    """diagram_model.png: the diagram model's growth rate against the planner rate, and the simulation.

    One panel per (robot rate, delay) that has measured-feedback runs (a row per robot rate, a column
    per delay; growth on a symmetric log axis); a curve per servo bandwidth:
    solid, the diagram as built (:func:`diagram_monodromy`); dashed, the same with read-compute-send
    link ends (``link_latency=False``). Each measured-feedback run is a marker at its planner rate and
    its model growth rate: red cross lost (diverged or vibrating), green circle calm; a
    ``read_compute_send`` run (on the dashed curve) a red triangle lost, a green square calm. None
    when the sweep has no measured-feedback run.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measured = [r for r in rows if r["fix"] in _MEASURED_FIXES and not r["error"]]
    if not measured:
        return None
    robot_rates = sorted({r["robot_hz"] for r in measured})
    delays = sorted({r["delay_ms"] for r in measured})
    servos = sorted({r["servo_rad_s"] for r in measured})
    fig, axes = plt.subplots(
        len(robot_rates),
        len(delays),
        squeeze=False,
        sharex=True,
        sharey=True,
        figsize=(max(6.4, 4.0 * len(delays)), max(4.8, 3.0 * len(robot_rates))),
    )
    for (i, robot_hz), (j, delay) in ((a, b) for a in enumerate(robot_rates) for b in enumerate(delays)):
        ax = axes[i, j]
        if not any(r["robot_hz"] == robot_hz and r["delay_ms"] == delay for r in measured):
            ax.set_visible(False)
            continue
        for k, servo in enumerate(servos):
            # The loop's arguments at this cell; only the planner rate changes along a curve.
            arguments = diagram_loop_arguments(
                sweep_scenario(base_scenario, robot_hz, robot_hz, delay, "none", servo_rad_s=servo)
            )
            for switches, style in (({}, "-"), ({"link_latency": False}, "--")):
                sigma = [
                    math.log(diagram_spectral_radius(**dict(arguments, f_p=float(f), **switches))) * robot_hz
                    for f in _MODEL_CURVE_HZ
                ]
                ax.plot(
                    _MODEL_CURVE_HZ,
                    sigma,
                    style,
                    color=f"C{k}",
                    lw=1.5,
                    label=f"{servo:g} rad/s" + (", read-compute-send" if switches else ", as built"),
                )
            for r in (
                r
                for r in measured
                if r["robot_hz"] == robot_hz and r["delay_ms"] == delay and r["servo_rad_s"] == servo
            ):
                scenario = sweep_scenario(base_scenario, r["haptic_hz"], robot_hz, delay, r["fix"], servo_rad_s=servo)
                lost = r["diverged"] or r["vibrating"]
                marker = (
                    ("^" if r["fix"] == "read_compute_send" else "x")
                    if lost
                    else ("s" if r["fix"] == "read_compute_send" else "o")
                )
                ax.plot(
                    r["planner_hz"],
                    _growth_per_s(scenario),
                    marker,
                    ms=9,
                    mew=2,
                    color="tab:red" if lost else "tab:green",
                    mfc="none",
                )
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(f"robot {robot_hz:g} Hz, {delay:g} ms each way", fontsize=9)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("planner rate [Hz]")
    for ax in axes[:, 0]:
        ax.set_ylabel("growth rate [1/s] (> 0: unstable)", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle(
        "Measured wiring, diagram model (lines) vs simulation (x lost, o calm; read-compute-send: ^ lost, square calm)",
        fontsize=10,
    )
    fig.tight_layout()
    path = Path(out_dir) / "diagram_model.png"
    try:
        with atomic_path(path) as temporary:
            fig.savefig(temporary, dpi=90)
    finally:
        plt.close(fig)
    return path
