"""The report sections only a vehicle's log gives (:mod:`mission.analysis.logcheck`), kept apart from the
common report (:mod:`mission.analysis.report` and :mod:`mission.analysis.recording` call in here through small
hooks): report.md sections, the summary lines, log.png, and the rerun entities.

log.png: the top view with the flown track coloured by flight mode (a failsafe's RTL shows as its own colour,
its switch marked), the GPS's fix type and satellite count against time, and the estimate-versus-GPS-versus-truth
distances against time.
"""
from __future__ import annotations

import io

import numpy as np

from .text import metres as _m, table as _table

MODE_COLOURS = {"AUTO": "#7b1fa2", "RTL": "#d32f2f", "SMART_RTL": "#ef6c00", "LAND": "#1565c0", "LOITER": "#2e7d32",
                "GUIDED": "#00838f", "BRAKE": "#6d4c41", "STABILIZE": "#757575", "ALT_HOLD": "#9e9d24", "POSHOLD": "#558b2f"}
OTHER_COLOUR = "#424242"
KIND_NAMES = {"dataflash": "DataFlash log", "tlog": "telemetry log (tlog)"}


# ---------------------------------------------------------------- text

def log_summary_lines(r: dict) -> list[str]:
    out = []
    log = r.get("log")
    if log:
        mission = log["mission"]
        out.append(f"log: {KIND_NAMES.get(log['kind'], log['kind'])} {log['file']} ({log['vehicle'] or 'vehicle not named'}), "
                   f"{log['samples']} position samples; "
                   + ("mission matches the plan" if mission.get("checked") else f"mission NOT checked: {mission.get('why')}"))
        fs = log["modes"]["failsafes"]
        if fs:
            out.append("log: FAILSAFE: " + "; ".join(f"{c['mode']} at t {c['t']:.1f} s ({c['reason']})" for c in fs))
        nav = log["navigation"].get("estimate_minus_truth")
        if nav and nav["horizontal"]["max"] is not None:
            out.append(f"log: estimate vs truth: horizontal mean {nav['horizontal']['mean']:.2f} m, max {nav['horizontal']['max']:.2f} m")
    dc = r.get("dataflash_check")
    if dc:
        out.append(dataflash_line(dc))
    return out


def dataflash_line(dc: dict) -> str:
    if "error" in dc:
        return f"dataflash: {dc['error']}"
    return f"dataflash {dc['file']}: {dc['cross_track']['verdict']}"


def log_markdown(r: dict) -> list[str]:
    """The log-only sections of report.md (none for a run without a log)."""
    parts = []
    log = r.get("log")
    if log:
        parts += [_source_section(log), _modes_section(log), _gps_section(log), _navigation_section(log)]
    if r.get("dataflash_check"):
        parts.append(_dataflash_section(r["dataflash_check"]))
    return parts


def _source_section(log: dict) -> str:
    m, tb = log["mission"], log["time_base"]
    check = (f"The mission in the log is this plan's mission ({m['items']} items; compared: {m['compared']}; flown at "
             f"{m['speed_m_s']:g} m/s, end action {m['end'] or 'other'})." if m.get("checked")
             else f"**The mission was not checked**: {m['why']}.")
    recs = ", ".join(f"{k} {v}" for k, v in log["records"].items())
    return (f"## The vehicle's log\n\n{KIND_NAMES.get(log['kind'], log['kind'])} `{log['file']}`, vehicle: "
            f"{log['vehicle'] or 'not named in the log'}. Records read: {recs}. {log['samples']} position samples kept "
            f"(armed, with a second either side): the vehicle's estimate, measured as flown.csv is everywhere else in "
            f"this report.\n\n"
            f"Time: {tb['clock']}; t = 0 is {tb['t0']} ({tb['t0_boot_s']:.3f} s after boot).\n\n{check}\n")


def _modes_section(log: dict) -> str:
    md = log["modes"]
    rows = [[_m(c["t"], 1), ("**" + c["mode"] + "**") if c.get("failsafe") else c["mode"], c["reason"] or "n/a",
             f"{c['east']:.1f}, {c['north']:.1f}, {c['up']:.1f}"] for c in md["changes"]]
    table = _table(["t (s)", "mode", "reason", "east, north, up (m)"], rows) if rows else "No mode records.\n"
    spent = ", ".join(f"{k} {v:.1f} s" for k, v in md["time_in_mode_s"].items())
    fs = md["failsafes"]
    head = (f"**Failsafe**: {', '.join(c['mode'] + ' (' + c['reason'] + ')' for c in fs)}.\n\n" if fs else "")
    return f"## Modes along the way\n\n{head}{table}\nTime in each mode over the samples kept: {spent or 'n/a'}.\n"


def _gps_section(log: dict) -> str:
    g = log["gps"]
    if not g:
        return "## GPS\n\nNo GPS records in the log.\n"
    if not g.get("samples"):
        return f"## GPS\n\n{g.get('note', 'no GPS records')}.\n"
    fixes = ", ".join(f"{k}: {v}" for k, v in g["fix_types"].items())
    s, h = g["satellites"], g["hdop"]
    hd = "n/a" if h is None else f"min {h['min']:.2f}, median {h['median']:.2f}, max {h['max']:.2f}"
    return (f"## GPS\n\n{g['samples']} fixes ({g['while']}). Fix types: {fixes}; worst {g['worst_fix']}; "
            f"{g['below_3d']} below a 3D fix. Satellites: min {s['min']}, median {s['median']:g}, max {s['max']}. HDOP: {hd}.\n")


def _navigation_section(log: dict) -> str:
    nav = log["navigation"]
    rows = []
    for key, what in (("estimate_minus_truth", "estimate - truth (navigation error)"), ("gps_minus_truth", "GPS - truth"),
                      ("estimate_minus_gps", "estimate - GPS")):
        d = nav.get(key)
        if not d or not d["samples"]:
            continue
        v = d.get("vertical")
        rows.append([what, d["samples"], _m(d["horizontal"]["mean"], 3), _m(d["horizontal"]["p95"], 3), _m(d["horizontal"]["max"], 3),
                     "n/a" if v is None else _m(v["mean"], 3), "n/a" if v is None else _m(v["max"], 3)])
    truth = nav.get("truth") or "none (not a simulator's log)"
    table = _table(["comparison", "samples", "horizontal mean", "p95", "max", "vertical mean", "max"], rows) if rows else "Nothing to compare.\n"
    return (f"## Estimate, GPS and truth\n\nTruth: {truth}. Distances in metres while armed, each pair at the second one's "
            f"times (linear interpolation); GPS only with a 3D fix or better. The GPS's own delay shows as a distance "
            f"along the track.\n\n{table}")


def _lag_text(dc: dict) -> str:
    """The telemetry's own stamping delay, where one was fitted (logcheck._stamp_lag)."""
    lag = dc["time_alignment"].get("telemetry_lag_s") or 0.0
    raw = dc["position_difference"].get("at_the_clocks", {}).get("horizontal")
    if not lag or not raw:
        return ""
    return (f" flown.csv's samples carry the positions the log has {abs(lag) * 1000:.0f} ms "
            f"{'before' if lag > 0 else 'after'} their stamps (the telemetry's own stamping): taken out for the "
            f"position comparison below (at the clocks alone: horizontal p95 {_m(raw['p95'], 3)} m).")


def _dataflash_section(dc: dict) -> str:
    if "error" in dc:
        return f"## flown.csv against the vehicle's DataFlash log\n\nNot compared: {dc['error']}\n"
    g, cov, ct, pd_ = dc["gaps"], dc["coverage"], dc["cross_track"], dc["position_difference"]
    tables = [("estimate", ct, ("flown.csv (estimate)", "the DataFlash log (POS, estimate)"))]
    if ct.get("truth"):
        tables.append(("truth", ct["truth"], ("flown.csv (truth, SIM_STATE)", "the DataFlash log (SIM, truth)")))
    rows = [[src, _m(t[key]["mean"], 3), _m(t[key]["rms"], 3), _m(t[key]["p95"], 3), _m(t[key]["max"], 3)]
            for _, t, names in tables for key, src in zip(("flown_csv", "dataflash"), names)]
    w = ct["window"]
    part = (f"Cross-track over one measured part, t {w['t_start']:.2f}-{w['t_end']:.2f} s ({w['from']}; "
            f"{w['flown_csv_samples']} flown.csv samples, {w['dataflash_samples']} log samples), each source on the same "
            f"quantity: the estimate against the estimate" + (", the truth against the truth" if ct.get("truth") else
                                                               f"; truth: {ct.get('truth_note')}") + ".\n\n"
            f"**{ct['verdict']}**\n\n")
    gaps = ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in g["intervals"]) or "none"
    mission = {True: "the mission in the log is the one uploaded"
               + (f" ({dc['mission_compared']})." if dc.get("mission_compared") else "."), False: "**the mission in the log differs from the upload**: "
               + "; ".join(dc.get("mission_differences", []))}.get(dc.get("mission_matches_upload"), "")
    truth = dc.get("truth_difference")
    truth_txt = (f" Truth in flown.csv vs the log's SIM: horizontal max {_m(truth['horizontal']['max'], 3)} m, vertical max "
                 f"{_m(truth['vertical']['max'], 3)} m." if truth else "")
    return (f"## flown.csv against the vehicle's DataFlash log\n\n`{dc['file']}`; {mission} Clocks aligned by "
            f"{dc['time_alignment']['how']} (shift {dc['time_alignment']['shift_s']:+.3f} s).{_lag_text(dc)}\n\n"
            f"Samples the link lost: {g['count']} gap(s) in flown.csv longer than {_m(g.get('limit_s'))} s: {gaps}; "
            f"{g['dataflash_samples_inside']} log samples fall inside them. flown.csv covers t {cov['flown_csv_s'][0]:.1f}-"
            f"{cov['flown_csv_s'][1]:.1f} s, the log {cov['dataflash_s'][0]:.1f}-{cov['dataflash_s'][1]:.1f} s "
            f"({cov['dataflash_after_flown_csv_s']:.1f} s after flown.csv ends).\n\n"
            f"Position, flown.csv at the log's times minus the log: horizontal max {_m(pd_.get('horizontal', {}).get('max'), 3)} m, "
            f"vertical max {_m(pd_.get('vertical', {}).get('max'), 3)} m over {pd_['samples']} samples.{truth_txt}\n\n"
            + part + _table(["cross-track from", "mean", "RMS", "p95", "max"], rows))


# ---------------------------------------------------------------- log.png

def log_figures(analysis) -> dict[str, bytes]:
    """{"log.png": ...} for an analysis of a log, else {}."""
    vlog = getattr(analysis, "vehicle_log", None)
    if vlog is None:
        return {}
    return {"log.png": log_png(analysis)}


def log_png(a, dpi: int = 100) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 11), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(3, 1, height_ratios=[2.6, 1.0, 1.0])
    log = a.report["log"]
    fig.suptitle(f"{KIND_NAMES.get(log['kind'], log['kind'])} {log['file']}: modes, GPS, estimate vs GPS vs truth", fontsize=12)
    _modes_top(fig.add_subplot(gs[0]), a)
    _gps_panel(fig.add_subplot(gs[1]), a)
    _nav_panel(fig.add_subplot(gs[2]), a)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def segments_by_mode(a):
    """(mode, index array) runs of consecutive samples in one mode, each run sharing its end sample with the next."""
    from .logcheck import mode_per_sample

    modes = mode_per_sample(a.vehicle_log)
    cuts = np.nonzero(modes[1:] != modes[:-1])[0] + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [len(modes)]])
    return [(modes[s], np.arange(s, min(e + 1, len(modes)))) for s, e in zip(starts, ends)]


def _modes_top(ax, a) -> None:
    from matplotlib.patches import Circle

    s, p = a.scenario, a.planned
    for o in s.obstacles:
        ax.add_patch(Circle((o.east, o.north), o.radius, color="#4e7d3a", alpha=0.5, lw=0))
    for k, o in enumerate(s.obstacles):
        ax.add_patch(Circle((o.east, o.north), s.safe_radii[k], fill=False, ls="--", color="#4e7d3a"))
    ax.plot(p[:, 0], p[:, 1], color="#f2c200", lw=3, label="planned", zorder=3)
    x = a.vehicle_log.flight.enu  # the estimate, sample for sample with the modes (a.log may be the truth)
    seen = set()
    for mode, idx in segments_by_mode(a):
        c = MODE_COLOURS.get(mode, OTHER_COLOUR)
        ax.plot(x[idx, 0], x[idx, 1], color=c, lw=1.8, zorder=5, label=None if mode in seen else f"flown in {mode}")
        seen.add(mode)
    tr = a.vehicle_log.truth
    if tr is not None:
        ax.plot(tr["east"], tr["north"], color="k", lw=0.7, ls=":", zorder=4, label="truth (simulator)")
    for k, c in enumerate(a.report["log"]["modes"]["changes"]):
        colour = "#d32f2f" if c.get("failsafe") else "k"
        ax.plot(c["east"], c["north"], "D", ms=6, color=colour, zorder=6)
        # staggered: switches at one place (on the ground, at the start) would print over each other
        ax.annotate(f"{c['mode']}" + (f" ({c['reason']})" if c.get("failsafe") else ""), (c["east"], c["north"]),
                    xytext=(6, 6 + 11 * (k % 4)), textcoords="offset points", fontsize=8, color=colour)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("flown track coloured by flight mode (diamonds: mode changes; red: a failsafe)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)


def _gps_panel(ax, a) -> None:
    g = a.vehicle_log.gps
    ax.set_title("GPS: satellites and fix type")
    ax.set_xlabel("t (s, vehicle clock)")
    if g is None or not len(g["t"]):
        ax.text(0.5, 0.5, "no GPS records", transform=ax.transAxes, ha="center")
        return
    ax.plot(g["t"], g["nsats"], color="tab:blue", lw=1.2, label="satellites")
    ax.set_ylabel("satellites")
    ax2 = ax.twinx()
    ax2.step(g["t"], g["fix"], where="post", color="tab:orange", lw=1.0, label="fix type (3 = 3D, 6 = RTK fixed)")
    ax2.set_ylabel("fix type")
    ax2.set_ylim(-0.5, 8.5)
    ax.set_xlim(a.log.t[0], a.log.t[-1])  # the samples kept (armed), not the whole log
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)


def nav_series(a) -> dict[str, tuple]:
    """name -> (t, horizontal distance) for estimate-truth, GPS-truth, estimate-GPS, where the log has them."""
    vlog, out = a.vehicle_log, {}
    f, g, tr = vlog.flight, vlog.gps, vlog.truth
    if tr is not None and len(tr["t"]) > 1:
        m = (f.t >= tr["t"][0]) & (f.t <= tr["t"][-1])
        out["estimate - truth"] = (f.t[m], np.hypot(f.enu[m, 0] - np.interp(f.t[m], tr["t"], tr["east"]),
                                                    f.enu[m, 1] - np.interp(f.t[m], tr["t"], tr["north"])))
    if g is not None and len(g["t"]) > 1:
        ge, gn, _ = a.scenario.frame.to_enu(g["lat"], g["lon"], g["alt"])
        m = (g["t"] >= f.t[0]) & (g["t"] <= f.t[-1]) & (g["fix"] >= 3)
        out["estimate - GPS"] = (g["t"][m], np.hypot(np.interp(g["t"][m], f.t, f.enu[:, 0]) - ge[m],
                                                     np.interp(g["t"][m], f.t, f.enu[:, 1]) - gn[m]))
        if tr is not None and len(tr["t"]) > 1:
            m2 = m & (g["t"] >= tr["t"][0]) & (g["t"] <= tr["t"][-1])
            out["GPS - truth"] = (g["t"][m2], np.hypot(ge[m2] - np.interp(g["t"][m2], tr["t"], tr["east"]),
                                                       gn[m2] - np.interp(g["t"][m2], tr["t"], tr["north"])))
    return out


def _nav_panel(ax, a) -> None:
    series = nav_series(a)
    for (name, (t, d)), c in zip(series.items(), ("tab:red", "tab:green", "tab:purple")):
        ax.plot(t, d, color=c, lw=1.0, label=name)
    ax.set_xlim(a.log.t[0], a.log.t[-1])
    ax.set_title("horizontal distance between estimate, GPS and truth")
    ax.set_xlabel("t (s, vehicle clock)")
    ax.set_ylabel("m")
    ax.grid(alpha=0.3)
    if series:
        ax.legend(loc="upper left", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no GPS or truth to compare", transform=ax.transAxes, ha="center")


# ---------------------------------------------------------------- rerun

def log_rerun(rec, a) -> None:
    """The log's own entities: the track per mode (/world/flown_by_mode/<MODE>), GPS satellites and fix
    (/plots/gps/...), the navigation distances (/plots/navigation/...)."""
    vlog = getattr(a, "vehicle_log", None)
    if vlog is None:
        return
    import rerun as rr

    x = a.vehicle_log.flight.enu  # the estimate, sample for sample with the modes (a.log may be the truth)
    by_mode: dict[str, list] = {}
    for mode, idx in segments_by_mode(a):
        by_mode.setdefault(mode, []).append(x[idx])
    for mode, strips in by_mode.items():
        rgb = tuple(int(MODE_COLOURS.get(mode, OTHER_COLOUR)[i:i + 2], 16) for i in (1, 3, 5))
        rec.log(f"world/flown_by_mode/{mode}", rr.LineStrips3D(strips, colors=[rgb], radii=[0.1], labels=[mode] * len(strips)),
                static=True)
    # The truth track itself is drawn by the recording from the log's true_* columns, as for a flight of ours.
    g = vlog.gps
    if g is not None and len(g["t"]):
        _series(rec, "plots/gps/satellites", g["t"], g["nsats"], "satellites", (31, 119, 180))
        _series(rec, "plots/gps/fix_type", g["t"], g["fix"], "fix type", (255, 127, 14))
    for name, (t, d) in nav_series(a).items():
        _series(rec, "plots/navigation/" + name.replace(" - ", "_minus_").replace(" ", "_"), t, d, name, (200, 30, 30))


def _series(rec, path, t, values, name, colour) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=[name], colors=[colour]), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn("flight_time", duration=np.asarray(t, float))],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def log_views(a) -> list[tuple[str, str]]:
    """Extra time-series tabs, (origin, name), for the recording's layout when it shows a log (the recording
    gives them the whole flight's time range, as its own plots)."""
    if getattr(a, "vehicle_log", None) is None:
        return []
    return [("/plots/gps", "GPS (satellites, fix)"), ("/plots/navigation", "estimate / GPS / truth (m)")]
