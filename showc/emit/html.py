"""OUT/report.html: the safety report people look at, one self-contained file.

Everything is inline (matplotlib's SVG backend, a little CSS, no script, no network): the
smallest separation over time against the safety distance, per-drone horizontal speed,
vertical speed, acceleration and altitude against the limits, top and side views of every
path with the no-fly zones and the geofence, the SCP cost per iteration of every
transition, the verifier's figures and the closest pairs.

Sizes stay small for large fleets: time series use at most MAX_TIMES samples; above
ENVELOPE_FROM drones the per-drone curves become envelopes (min, median, max over the
fleet) and the path views are rasterized inside their SVG; paths keep at most
MAX_PATH_POINTS points per drone. Each plot is a <figure> with the id of PLOTS (tests and
readers find them by id).

Reads the compiled show through `CompiledShow`'s typed fields (show frame: metres, ENU).
"""

from __future__ import annotations

import html
import io
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from showc.compiled.show import CompiledShow
from showc.names import drone_name
from showc.verify import squared_distance_min

MAX_TIMES = 600  # samples per time series
MAX_PATH_POINTS = 150  # per drone in the path views
ENVELOPE_FROM = 100  # drones: from here on, envelopes instead of one curve per drone
WORST_PAIRS = 10

PLOTS = (
    "plot-separation",
    "plot-speed-xy",
    "plot-speed-z",
    "plot-accel",
    "plot-altitude",
    "plot-top",
    "plot-side",
    "plot-convergence",
)
TABLES = ("table-verification", "table-pairs", "table-transitions")

_CSS = """
body { font-family: system-ui, sans-serif; margin: 24px auto; max-width: 1000px; color: #222;
       background: #fff; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
figure { margin: 8px 0; } figure svg { width: 100%; height: auto; display: block; }
.views { display: flex; gap: 12px; } .views figure { flex: 1; }
table { border-collapse: collapse; font-size: 0.9em; }
td, th { padding: 3px 10px; border-bottom: 1px solid #ddd; text-align: right; }
td:first-child, th:first-child { text-align: left; }
.pass { color: #087f23; font-weight: bold; } .fail { color: #c62828; font-weight: bold; }
"""


def _figure(width_in: float, height_in: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), layout="constrained")


def _svg(fig: Any, name: str) -> str:
    """The figure as an inline <svg> element, its ids salted by `name` (unique in the page)."""
    import matplotlib

    buffer = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": name, "svg.fonttype": "none"}):
        fig.savefig(buffer, format="svg", metadata={"Date": None})  # same input, same bytes
    text = buffer.getvalue()
    return text[text.index("<svg") :]  # no XML declaration or doctype inside HTML


def _stride(count: int, most: int) -> np.ndarray:
    """Indices 0..count-1, at most `most` of them, always with the last."""
    if count <= most:
        return np.arange(count)
    picked = np.linspace(0, count - 1, most).round().astype(int)
    return np.unique(picked)


def _series(
    ax: Any,
    t_s: np.ndarray,
    values: np.ndarray,
    label: str,
    colour: str = "#1565c0",
) -> None:
    """Per-drone curves (n, k) against t_s (k,): one line each, or the fleet's envelope."""
    from matplotlib.collections import LineCollection

    n = len(values)
    if n <= ENVELOPE_FROM:
        lines = np.stack([np.broadcast_to(t_s, values.shape), values], axis=2)
        ax.add_collection(LineCollection(list(lines), colors=colour, linewidths=0.6, alpha=0.45))
        ax.plot([], [], color=colour, lw=0.8, label=f"{label}, each of {n} drones")
    else:
        low, mid, high = np.percentile(values, [0, 50, 100], axis=0)
        ax.fill_between(
            t_s, low, high, color=colour, alpha=0.25, lw=0, label=f"{label}, min-max of {n}"
        )
        ax.plot(t_s, mid, color=colour, lw=0.8, label="median")
    ax.set_xlim(float(t_s[0]), float(t_s[-1]) if t_s[-1] > t_s[0] else float(t_s[0]) + 1.0)
    if np.isfinite(values).any():
        ax.set_ylim(*_padded(float(np.nanmin(values)), float(np.nanmax(values))))


def _padded(low: float, high: float) -> tuple[float, float]:
    span = high - low
    pad = 0.06 * span if span > 0 else max(abs(high), 1.0) * 0.1
    return low - pad, high + pad


def _limit(ax: Any, value: float, label: str, colour: str = "#c62828") -> None:
    if math.isfinite(value):
        ax.axhline(value, color=colour, lw=1.2, ls="--", label=label)
        low, high = ax.get_ylim()
        ax.set_ylim(min(low, value - 0.05 * abs(value) - 0.1), max(high, value * 1.05 + 0.1))


def _time_plot(name: str, ylabel: str, draw: Callable[[Any], None]) -> str:
    fig = _figure(9.5, 2.9)
    ax = fig.add_subplot()
    draw(ax)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
    return _svg(fig, name)


def _limits_plot(
    name: str,
    ylabel: str,
    t_s: np.ndarray,
    curves: tuple[np.ndarray, str, str],
    lines: list[tuple[float, str, str]],
) -> str:
    """Per-drone curves (values (n, k), label, colour) with limit lines (value, label, colour)."""

    def draw(ax: Any) -> None:
        _series(ax, t_s, *curves)
        for value, label, colour in lines:
            _limit(ax, value, label, colour)

    return _time_plot(name, ylabel, draw)


def _nearest_per_sample(positions_m: np.ndarray, samples: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per sample of `samples`: the smallest distance in the fleet, and per drone its nearest
    neighbour (index, distance), (k,), (k, n), (k, n)."""
    n = positions_m.shape[0]
    smallest = np.full(len(samples), np.inf)
    neighbour = np.zeros((len(samples), n), dtype=int)
    distance = np.full((len(samples), n), np.inf)
    if n < 2:
        return smallest, neighbour, distance
    for row, k in enumerate(samples):
        d, j = cKDTree(positions_m[:, k]).query(positions_m[:, k], k=2)
        neighbour[row], distance[row] = j[:, 1], d[:, 1]
        smallest[row] = d[:, 1].min()
    return smallest, neighbour, distance


def _pair_minimum(compiled: CompiledShow, i: int, j: int) -> tuple[float, float]:
    """Exact continuous-time minimum distance of drones i and j over the show, and when."""
    traj = compiled.trajectory
    h = np.diff(traj.times_s)[:, None]
    dp = traj.positions_m[i, :-1] - traj.positions_m[j, :-1]
    dv = traj.velocities_mps[i, :-1] - traj.velocities_mps[j, :-1]
    da = traj.accelerations_mps2[i] - traj.accelerations_mps2[j]
    if len(h) == 0:
        return float(np.linalg.norm(traj.positions_m[i, 0] - traj.positions_m[j, 0])), 0.0
    squared, s = squared_distance_min(dp, dv * h, 0.5 * da * h * h)
    k = int(np.argmin(squared))
    return float(np.sqrt(squared[k])), float(traj.times_s[k] + s[k] * h[k, 0])


def _worst_pairs(
    compiled: CompiledShow, neighbour: np.ndarray, distance: np.ndarray
) -> list[tuple[float, float, int, int]]:
    """The closest pairs: candidates from each drone's nearest neighbour at the sampled
    times (and the verifier's closest pair), each then measured exactly between samples."""
    n = neighbour.shape[1] if neighbour.ndim == 2 else 0
    own = np.broadcast_to(np.arange(n), neighbour.shape)
    codes = (np.minimum(own, neighbour) * n + np.maximum(own, neighbour)).ravel()
    flat = distance.ravel()
    finite = np.isfinite(flat)
    codes, flat = codes[finite], flat[finite]
    order = np.lexsort((flat, codes))  # by pair, closest first
    first = order[np.r_[True, np.diff(codes[order]) != 0]] if len(order) else order
    closest = {
        (int(c) // n, int(c) % n): float(d) for c, d in zip(codes[first], flat[first], strict=True)
    }
    names = {drone_name(i): i for i in range(compiled.trajectory.n_drones)}
    verified = compiled.verification.min_separation.drones
    if len(verified) == 2 and all(d in names for d in verified):
        a, b = sorted(names[d] for d in verified)
        closest.setdefault((a, b), 0.0)
    candidates = sorted(closest, key=lambda key: closest[key])[: 3 * WORST_PAIRS]
    exact = [(*_pair_minimum(compiled, i, j), i, j) for i, j in candidates]
    return sorted(exact)[:WORST_PAIRS]


def _separation_plot(compiled: CompiledShow, t_s: np.ndarray, smallest: np.ndarray) -> str:
    sep = compiled.verification.min_separation

    def draw(ax: Any) -> None:
        ax.plot(t_s, smallest, color="#1565c0", lw=1.2, label="smallest distance in the fleet")
        ax.set_xlim(float(t_s[0]), float(max(t_s[-1], t_s[0] + 1.0)))
        finite = smallest[np.isfinite(smallest)]
        if len(finite):
            ax.set_ylim(0.0, float(finite.max()) * 1.08 + 0.1)
        _limit(ax, compiled.safety_distance_m, f"safety distance {compiled.safety_distance_m:g} m")
        if math.isfinite(sep.distance_m) and sep.t_s is not None:
            ax.plot(
                [sep.t_s],
                [sep.distance_m],
                "o",
                color="#c62828",
                ms=5,
                label=f"verified minimum {sep.distance_m:.3f} m ({' & '.join(sep.drones)})",
            )

    return _time_plot("separation", "distance (m)", draw)


def _path_lines(compiled: CompiledShow, axes: tuple[int, int]) -> np.ndarray:
    positions = compiled.trajectory.positions_m
    keep = _stride(positions.shape[1], MAX_PATH_POINTS)
    return positions[:, keep][:, :, list(axes)]


def _path_colours(n: int) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["viridis"](np.linspace(0.0, 0.9, max(n, 1)))[:n]


def _view(compiled: CompiledShow, name: str, top: bool) -> str:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon, Rectangle

    n = compiled.trajectory.n_drones
    fig = _figure(5.6, 5.2 if top else 4.2)
    ax = fig.add_subplot()
    lines = _path_lines(compiled, (0, 1) if top else (0, 2))
    paths = LineCollection(
        list(lines),
        colors=_path_colours(n),
        linewidths=0.7,
        alpha=0.7,
        rasterized=n > ENVELOPE_FROM,
    )
    ax.add_collection(paths)
    points = lines.reshape(-1, 2)
    lows, highs = points.min(axis=0), points.max(axis=0)
    for zone in compiled.zones:
        x, y = zone.center_xy_m
        if top:
            patch: Any = Circle((x, y), zone.radius_m, color="#c62828", alpha=0.35)
        else:
            bottom = max(zone.z_min_m, min(lows[1], 0.0))
            topz = min(zone.z_max_m, highs[1] + 5.0)
            patch = Rectangle(
                (x - zone.radius_m, bottom),
                2 * zone.radius_m,
                topz - bottom,
                color="#c62828",
                alpha=0.3,
            )
        ax.add_patch(patch)
        lows = np.minimum(lows, [x - zone.radius_m, lows[1]])
        highs = np.maximum(highs, [x + zone.radius_m, highs[1]])
    ax.plot([], [], color="#c62828", alpha=0.5, lw=6, label="no-fly zone")
    fence = compiled.fence
    if fence is not None:
        vertices = fence.vertices_xy_m
        if top:
            ax.add_patch(Polygon(vertices, closed=True, fill=False, ec="#ef6c00", lw=1.5, ls="--"))
            lows = np.minimum(lows, vertices.min(axis=0))
            highs = np.maximum(highs, vertices.max(axis=0))
        else:
            lows[0] = min(lows[0], float(vertices[:, 0].min()))
            highs[0] = max(highs[0], float(vertices[:, 0].max()))
            if math.isfinite(fence.ceiling_m):
                highs[1] = max(highs[1], fence.ceiling_m)
            for x in (vertices[:, 0].min(), vertices[:, 0].max()):
                ax.axvline(float(x), color="#ef6c00", lw=1.5, ls="--")
            if math.isfinite(fence.ceiling_m):
                ax.axhline(fence.ceiling_m, color="#ef6c00", lw=1.5, ls="--")
        ax.plot([], [], color="#ef6c00", ls="--", label="geofence")
    homes = compiled.homes_m
    ax.plot(
        homes[:, 0], homes[:, 1] if top else homes[:, 2], ".", color="#333", ms=3, label="homes"
    )
    pad = 0.05 * float(max(highs - lows)) + 1.0
    ax.set_xlim(lows[0] - pad, highs[0] + pad)
    ax.set_ylim(lows[1] - pad, highs[1] + pad)
    if top:
        ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)" if top else "z up (m)")
    ax.set_title("top view" if top else "side view (from the south)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
    return _svg(fig, name)


def _convergence(compiled: CompiledShow) -> str:
    fig = _figure(9.5, 3.2)
    ax = fig.add_subplot()
    drawn = 0
    for t in compiled.transitions:
        rows = [r for r in t.rows if r.cost is not None]
        if t.iterations == 0 or not rows:
            continue
        ax.plot(
            [r.iteration for r in rows],
            [r.cost for r in rows],
            "o-",
            ms=3,
            lw=1.2,
            label=f"{t.source} -> {t.target}",
        )
        drawn += 1
    if drawn:
        costs = [r.cost for t in compiled.transitions for r in t.rows if r.cost is not None]
        if min(costs) > 0:
            ax.set_yscale("log")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
    else:
        ax.text(
            0.5,
            0.5,
            "no transition needed SCP: the straight-line guesses were clear",
            ha="center",
            va="center",
            transform=ax.transAxes,
            fontsize=12,
            color="#1565c0",
        )
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("SCP iteration (0: initial guess)")
    ax.set_ylabel("cost")
    ax.grid(alpha=0.3)
    return _svg(fig, "convergence")


def _number(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return html.escape(str(value)) + unit


def _table(table_id: str, header: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _verification_rows(compiled: CompiledShow) -> list[tuple[str, str, str]]:
    figures = {k: json.loads(v) for k, v in compiled.verification.figures_json.items()}
    limits = compiled.limits
    sep = compiled.verification.min_separation
    where = f" ({' & '.join(sep.drones)} at {sep.t_s:.2f} s)" if sep.t_s is not None else ""
    rows = [
        (
            "min separation (continuous)",
            _number(figures.get("min_separation_m"), " m") + html.escape(where),
            f">= {compiled.safety_distance_m:.3f} m",
        ),
        ("min no-fly clearance", _number(figures.get("min_obstacle_clearance_m"), " m"), ">= 0"),
        ("min geofence clearance", _number(figures.get("min_fence_clearance_m"), " m"), ">= 0"),
        (
            "max horizontal speed",
            _number(figures.get("max_speed_xy_mps"), " m/s", 2),
            f"{limits.max_speed_xy_mps:g} m/s",
        ),
        (
            "max climb",
            _number(figures.get("max_speed_up_mps"), " m/s", 2),
            f"{limits.max_speed_up_mps:g} m/s",
        ),
        (
            "max descent",
            _number(figures.get("max_speed_down_mps"), " m/s", 2),
            f"{limits.max_speed_down_mps:g} m/s",
        ),
        (
            "max acceleration",
            _number(figures.get("max_accel_mps2"), " m/s²", 2),
            f"{limits.max_accel_mps2:g} m/s²",
        ),
        (
            "min altitude in flight",
            _number(figures.get("min_altitude_m"), " m", 2),
            f">= {limits.min_altitude_m:g} m",
        ),
        (
            "max altitude",
            _number(figures.get("max_altitude_m"), " m", 2),
            f"<= {limits.max_altitude_m:g} m",
        ),
        ("terminal error max", _number(figures.get("terminal_error_max_m"), " m", 6), ""),
        ("pair-intervals checked exactly", _number(figures.get("pairs_checked")), ""),
        ("violations", _number(figures.get("violation_count")), "0"),
    ]
    return rows


def _transition_rows(compiled: CompiledShow) -> list[tuple[str, str, str, str, str]]:
    rows = []
    for t in compiled.transitions:
        costs = [r.cost for r in t.rows if r.cost is not None]
        statuses = sorted({r.status for r in t.rows if r.status})
        rows.append(
            (
                html.escape(f"{t.source} -> {t.target}"),
                str(t.iterations),
                _number(costs[0] if costs else None, "", 4),
                _number(costs[-1] if costs else None, "", 4),
                html.escape(", ".join(statuses)) or "-",
            )
        )
    return rows


def report_html(compiled: CompiledShow) -> str:
    """The whole report page (text)."""
    traj = compiled.trajectory
    n, samples = traj.positions_m.shape[:2]
    keep = _stride(samples, MAX_TIMES)
    t_s = traj.times_s[keep]
    smallest, neighbour, distance = _nearest_per_sample(traj.positions_m, keep)
    v = traj.velocities_mps[:, keep]
    # Acceleration holds over each interval: the interval starting at each kept sample.
    a = np.linalg.norm(traj.accelerations_mps2, axis=2)
    a_kept = (
        a[:, np.minimum(keep, max(a.shape[1] - 1, 0))] if a.shape[1] else np.zeros((n, len(keep)))
    )
    limits = compiled.limits
    plots = {
        "plot-separation": _separation_plot(compiled, t_s, smallest),
        "plot-speed-xy": _limits_plot(
            "speed-xy",
            "horizontal speed (m/s)",
            t_s,
            (np.linalg.norm(v[:, :, :2], axis=2), "horizontal speed", "#1565c0"),
            [(limits.max_speed_xy_mps, f"limit {limits.max_speed_xy_mps:g} m/s", "#c62828")],
        ),
        "plot-speed-z": _limits_plot(
            "speed-z",
            "vertical speed (m/s)",
            t_s,
            (v[:, :, 2], "climb (+) / descent (-)", "#2e7d32"),
            [
                (
                    limits.max_speed_up_mps,
                    f"climb limit {limits.max_speed_up_mps:g} m/s",
                    "#c62828",
                ),
                (
                    -limits.max_speed_down_mps,
                    f"descent limit {limits.max_speed_down_mps:g} m/s",
                    "#6a1b9a",
                ),
            ],
        ),
        "plot-accel": _limits_plot(
            "accel",
            "acceleration (m/s²)",
            t_s,
            (a_kept, "|acceleration|", "#ef6c00"),
            [(limits.max_accel_mps2, f"limit {limits.max_accel_mps2:g} m/s²", "#c62828")],
        ),
        "plot-altitude": _limits_plot(
            "altitude",
            "altitude z (m)",
            t_s,
            (traj.positions_m[:, keep, 2], "altitude", "#00838f"),
            [
                (limits.max_altitude_m, f"max {limits.max_altitude_m:g} m", "#c62828"),
                (limits.min_altitude_m, f"min in flight {limits.min_altitude_m:g} m", "#6a1b9a"),
            ],
        ),
        "plot-top": _view(compiled, "top", top=True),
        "plot-side": _view(compiled, "side", top=False),
        "plot-convergence": _convergence(compiled),
    }
    pairs = _worst_pairs(compiled, neighbour, distance)
    pair_rows = [
        (
            drone_name(i),
            drone_name(j),
            f"{d:.3f} m",
            f"{t:.2f} s",
            f"{d - compiled.safety_distance_m:+.3f} m",
        )
        for d, t, i, j in pairs
    ]
    passed = compiled.verification.passed
    verdict = '<span class="pass">verified</span>' if passed else '<span class="fail">FAILED</span>'

    def fig(plot_id: str) -> str:
        return f'<figure id="{plot_id}" class="plot">{plots[plot_id]}</figure>'

    mode = "each drone" if n <= ENVELOPE_FROM else "min-max envelope and median over the fleet"
    body = f"""
<h1>{html.escape(compiled.name)}: safety report</h1>
<p>{verdict}: {n} drones, {compiled.duration_s:.1f} s, safety distance
{compiled.safety_distance_m:g} m centre to centre. Show frame: metres, x east, y north, z up.
Curves at {len(keep)} of {samples} planning samples ({mode}); the verified figures are exact
in continuous time.</p>
<h2>Separation</h2>{fig("plot-separation")}
<h2>Limits</h2>{fig("plot-speed-xy")}{fig("plot-speed-z")}{fig("plot-accel")}{fig("plot-altitude")}
<h2>Paths</h2><div class="views">{fig("plot-top")}{fig("plot-side")}</div>
<h2>SCP convergence</h2>{fig("plot-convergence")}
{_table("table-transitions", ("transition", "SCP iterations", "first cost", "last cost", "solver status"), _transition_rows(compiled))}
<h2>Verification</h2>
{_table("table-verification", ("check", "value", "limit"), _verification_rows(compiled))}
<h2>Closest pairs</h2>
<p>Candidates from every drone's nearest neighbour at the sampled times and the verifier's
closest pair; each distance is the exact minimum over the whole show.</p>
{_table("table-pairs", ("drone", "drone", "closest", "at", "margin"), pair_rows)}
"""
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(compiled.name)}: safety report</title>"
        f"<style>{_CSS}</style></head><body>{body}</body></html>\n"
    )
    return page


def write_report_html(compiled: CompiledShow, path: Path) -> dict[str, str]:
    """Write report.html; returns its entry for report.json's outputs."""
    path.write_text(report_html(compiled), encoding="utf-8")
    return {"report_html": path.name}
