"""The inspection's report parts (:mod:`mission.analysis.inspection`): its summary lines, its report.md section,
inspection.png (each structure's faces unrolled with what was covered, and each photo's position and pointing
error against its limit). :mod:`mission.analysis.report` calls in here through small hooks; an analysis without an
inspection gets nothing. Its rerun entities (the photos' frustums, the coverage painted photo by photo) are
:mod:`mission.analysis.inspectionview`'s, the live stream's too."""
from __future__ import annotations

import io

import numpy as np

from .text import table as _table

COVERED = "#2e7d32"
COARSE = "#f9a825"  # seen, but only at a GSD coarser than asked x the tolerance
UNSEEN = "#c62828"
PHOTO = "#1565c0"
# A face drawn at most this many times as high as wide (inspection_png): a mast 53 m high and 4.5 m round, drawn to
# scale, was a panel 15 px wide whose along-axis labels ran into one another ("0.20.5"); its along axis is
# stretched instead, and said.
MAX_FACE_RATIO = 4.0
# A face drawn more than this many times as high as wide gets two along ticks, its ends: the three-target scene's tank
# faces (1.4 x 9.9 m, drawn at 4:1, about 27 px wide) ran "0.0", "0.5" and "1.0" together.
NARROW_RATIO = 2.0


def _f(v, digits=2, unit="") -> str:
    return "n/a" if v is None else f"{v:.{digits}f}{unit}"


def _pc(v) -> str:
    return "not asked" if v is None else f"{100 * v:.1f} %"


# ---------------------------------------------------------------- text

def inspection_summary_lines(r: dict) -> list[str]:
    ins = r.get("inspection")
    if not ins:
        return []
    if "error" in ins:
        return [f"inspection: not judged: {ins['error']}"]
    ph, cov = ins["photos"], ins["coverage"]
    out = [f"inspection: {100 * cov['overall_share']:.1f} % of the asked faces ({cov['area_m2']:.0f} m2) covered at "
           f"{ins['gsd_cm_px_asked']:.3g} cm/px x {ins['gsd_tolerance']:g} (as planned {100 * cov['as_planned_share']:.1f} %)"
           + _whole(cov) + f"; photos planned {ph['planned']}, taken {ph['taken']}, "
           f"matched {ph['matched']}"
           + (f", missing {len(ph['missing'])}" if ph["missing"] else "") + (f", extra {len(ph['extra'])}" if ph["extra"] else "")]
    if ph["matched"]:
        p, a = ph["position_error_m"], ph["pointing_error_deg"]
        out.append(f"inspection: photo position error max {p['max']:.2f} m, p95 {p['p95']:.2f} m; pointing error max "
                   f"{a['max']:.2f} deg, p95 {a['p95']:.2f} deg (on the {ins['measured_on']})")
    for u in cov["unphotographed"][:4]:
        out.append("inspection: not photographed at the asked GSD: " + _where(u))
    for u in cov.get("unasked", []):
        out.append("inspection: not asked: " + _unasked(u))
    out += [f"inspection: {n}" for n in ins["notes"]]
    return out


def _whole(cov: dict) -> str:
    """The whole structures' share beside the asked one, where part of a face is not asked (information)."""
    w = cov.get("whole")
    if not w or not cov.get("unasked"):
        return ""
    return (f"; the whole structure{'s' if len(cov.get('targets', [])) > 1 else ''} {100 * w['covered_share']:.1f} % "
            f"of {w['area_m2']:.0f} m2 (as planned {100 * w['as_planned_share']:.1f} %, not a check)")


def _unasked(u: dict) -> str:
    from .inspection import UNASKED_WHY

    spans = " and ".join(f"{a:.1f}-{b:.1f} m" for a, b in u["height_m"])
    return (f"{u['target']} {u['face']} {spans} up ({u['area_m2']:.1f} m2, {100 * u['covered_share']:.0f} % of it covered "
            f"anyway): {UNASKED_WHY}")


def _where(u: dict) -> str:
    if "height_m" in u:
        runs = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in u.get("along_runs_m", [u["along_m"]]))
        more = f" and {u['more_runs']} more" if u.get("more_runs") else ""
        return (f"{u['target']} {u['face']} from {u['height_m'][0]:.1f} to {u['height_m'][1]:.1f} m up, "
                f"{runs}{more} m along ({100 * u['uncovered_share']:.0f} % of that band)")
    return (f"{u['target']} {u['face']} {u['along_m'][0]:.1f}-{u['along_m'][1]:.1f} m x {u['across_m'][0]:.1f}-"
            f"{u['across_m'][1]:.1f} m ({100 * u['uncovered_share']:.0f} % of that part)")


def inspection_markdown(r: dict) -> list[str]:
    ins = r.get("inspection")
    if not ins:
        return []
    if "error" in ins:
        return [f"## Inspection\n\nNot judged: {ins['error']}\n"]
    ph, cov, d = ins["photos"], ins["coverage"], ins["definitions"]
    parts = ["## Inspection\n",
             f"Log `{ins['log']['file']}`: photos from its {ins['log']['photo_message'] or 'no'} records; mount angles: "
             f"{ins['log']['mount_angles']}. Positions judged on the {ins['measured_on']}. Camera {ins['camera']['name']}, "
             f"asked {ins['gsd_cm_px_asked']:.3g} cm/px, overlap {ins['overlap_asked_percent']['front']:g}/"
             f"{ins['overlap_asked_percent']['side']:g} % (report.json `inspection`; inspection.png).\n",
             "Definitions: " + "; ".join(f"**{k}**: {v}" for k, v in d.items()) + ".\n",
             "### Coverage\n",
             _table(["target", "face", "asked m2", "covered", "seen at all", "as planned", "whole face", "best GSD",
                     "median GSD"],
                    [[f["target"], f["face"], f"{f['area_m2']:.1f}", _pc(f["covered_share"]), _pc(f["seen_share"]),
                      _pc(f["as_planned_share"]), f"{_pc(f['whole']['covered_share'])} of {f['whole']['area_m2']:.1f} m2"
                      if "whole" in f else "", _f(f["gsd_cm_px"]["best"], 3), _f(f["gsd_cm_px"]["median"], 3)]
                     for f in cov["faces"]]),
             f"\nOverall: **{100 * cov['overall_share']:.1f} %** of the asked {cov['area_m2']:.1f} m2 (the plan's own photos "
             f"taken exactly as planned: {100 * cov['as_planned_share']:.1f} %)"
             + (f"; the whole structures, the unasked part too (information, not a check): "
                f"{100 * cov['whole']['covered_share']:.1f} % of {cov['whole']['area_m2']:.1f} m2 (as planned "
                f"{100 * cov['whole']['as_planned_share']:.1f} %)" if cov.get("whole") else "") + ".\n"]
    if cov.get("asked"):
        parts.append("Asked: " + "; ".join(
            f"{a['target']} faces {a['faces_asked_m'][0]:.2f}-{a['faces_asked_m'][1]:.2f} m"
            + (f" of {a['height_m']:.2f} m" if a.get("height_m") is not None else " (taller than the box)")
            + (", its roof" if a.get("roof") else "") for a in cov["asked"]) + f" (from {cov['asked_from']}).\n")
    if cov.get("unasked"):
        parts.append("Not asked (beyond what the band lets the camera photograph at the asked GSD):\n\n"
                     + "\n".join(f"- {_unasked(u)}" for u in cov["unasked"]) + "\n")
    if cov["unphotographed"]:
        parts.append("Not photographed at the asked GSD:\n\n" + "\n".join(f"- {_where(u)}" for u in cov["unphotographed"]) + "\n")
    parts.append("### Photos\n")
    parts.append(f"Planned {ph['planned']}, taken {ph['taken']}, matched {ph['matched']}."
                 + ("" if ph["judged_against_plan"] else f" Not matched to the plan's: {ph['not_matched_why']}.") + "\n")
    if ph["missing"]:
        parts.append("Missing (planned, not taken): " + ", ".join(f"photo {m['planned_index']} ({m['what']})" for m in ph["missing"]) + "\n")
    if ph["extra"]:
        parts.append("Extra (taken, not planned): " + ", ".join(f"log photo {m['log_index']} at t {m['t_s']:.1f} s" for m in ph["extra"]) + "\n")
    if ph["matched"]:
        p, a = ph["position_error_m"], ph["pointing_error_deg"]
        parts.append(f"Position error: mean {p['mean']:.3f} m, p95 {p['p95']:.3f} m, max {p['max']:.3f} m. "
                     f"Pointing error: mean {a['mean']:.2f} deg, p95 {a['p95']:.2f} deg, max {a['max']:.2f} deg.\n")
        rows = [[str(x["planned_index"]), str(x["log_index"]), f"{x['t_s']:.1f}", f"{x['target']} {x['face']}",
                 f"{x['position_error_m']:.3f}", f"{x['pointing_error_deg']:.2f}",
                 x["pointing"]["pitch"].split(":")[0].split(" (")[0],
                 _f(x["footprint"]["gsd_cm_px_centre"], 3), x["footprint"]["centre_on"] or "nothing"]
                for x in ph["list"] if "planned_index" in x]
        worst = sorted(rows, key=lambda row: -float(row[4]))[:10]
        parts.append("The ten worst by position:\n\n" + _table(["planned", "log", "t s", "what", "position m", "pointing deg",
                                                                 "pitch", "GSD cm/px", "centre ray meets"], worst))
    ov = ins.get("overlap")
    if ov:
        parts.append("\n### Overlap\n")
        for kind in ("front", "side"):
            o = ov[kind]
            if o["pairs"]:
                low = o["least"]
                parts.append(f"- {kind}: {o['pairs']} neighbour pairs, least {100 * o['min']:.1f} % (photos {low['planned'][0]} "
                             f"and {low['planned'][1]}, {low['what']}; {100 * low['as_planned']:.1f} % as planned), median "
                             f"{100 * o['median']:.1f} %; {len(o['below_required'])} below what they need; "
                             f"{o['planned_below_asked']} planned below the asked (photos either side of a part "
                             "they cannot see)")
        if ov["not_measured"]:
            parts.append(f"- {ov['not_measured']} neighbour pair(s) not measured: a photo of the pair was not taken")
        parts.append("")
    parts.append("### Checks\n\n" + _table(["check", "result", "value", "limit", "what"],
                                            [[c["name"], "pass" if c["passed"] else "**FAIL**", _f(c["value"], 3),
                                              _f(c["limit"], 3), c["what"]] for c in ins["checks"]]))
    if ins["notes"]:
        parts.append("\n" + "\n".join(f"- {n}" for n in ins["notes"]) + "\n")
    return ["\n".join(parts)]


# ---------------------------------------------------------------- inspection.png

def inspection_figures(analysis) -> dict[str, bytes]:
    j = getattr(analysis, "inspection", None)
    return {} if j is None else {"inspection.png": inspection_png(j)}


def inspection_png(j, dpi: int = 100) -> bytes:
    """inspection_judged_figure as a PNG."""
    buf = io.BytesIO()
    inspection_judged_figure(j, dpi).savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def inspection_judged_figure(j, dpi: int = 100):
    """Each asked face unrolled (along it, up it; a roof from above; one more than MAX_FACE_RATIO times as high as
    wide drawn wider, and said; one more than NARROW_RATIO times with its ends as its only along ticks): green
    covered, amber seen only coarser than asked x the tolerance, red unseen;
    below, each matched photo's position and pointing error with its limit. A matplotlib Figure (Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    from mstlbo.inspection.surface import covered

    from .inspection import MAX_POINTING_ERROR_DEG, MAX_POSITION_ERROR_M

    faces = j.faces
    n = len(faces)
    cols = min(5, max(1, n))
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(max(9.6, 3.2 * cols), 2.6 * rows + 3.4), dpi=dpi)
    height = 2.6 * rows + 3.4
    grid = fig.add_gridspec(rows + 1, cols, height_ratios=[*([1.0] * rows), 1.15], hspace=0.55, wspace=0.3,
                            top=1.0 - 0.85 / height, bottom=0.45 / height)
    cmap = ListedColormap([UNSEEN, COARSE, COVERED])
    start = 0
    for k, f in enumerate(faces):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        g = j.best_gsd[start:start + len(f.points)]
        start += len(f.points)
        asked = (j.asked[start - len(f.points):start] if j.asked is not None and len(j.asked) == len(j.best_gsd)
                 else np.ones(len(f.points), bool))
        state = np.where(np.isfinite(g), np.where(covered(g, j.asked_gsd), 2, 1), 0)
        img = np.full(f.shape, np.nan)
        img[f.row, f.col] = state
        du = f.u.max() + (f.u.min() if len(f.u) else 0)
        dv = f.v.max() + (f.v.min() if len(f.v) else 0)
        stretch = (dv / du) / MAX_FACE_RATIO if du > 0 and dv / du > MAX_FACE_RATIO else 1.0
        ax.imshow(img, origin="lower", cmap=cmap, vmin=0, vmax=2, extent=(0, du, 0, dv),
                  aspect="equal" if stretch == 1.0 else 1.0 / stretch, interpolation="nearest")
        if du > 0 and dv / du > NARROW_RATIO:  # a narrow panel: its ends alone, so that their labels stay apart
            ax.set_xticks([0.0, du], ["0", f"{du:.3g}"])
        whole = float((state == 2).mean()) if len(state) else 0.0
        if asked.all():
            share, title = whole, f"{f.target} {f.face}: {100 * whole:.0f} %"
        else:  # the unasked part greyed over, the asked heights' edges dashed; the share is the asked part's
            share = float((state[asked] == 2).mean()) if asked.any() else None
            lo, hi = j.asked_heights.get(f.target, (0.0, f.height_m))
            for a, b in ((0.0, lo), (hi, dv)):
                if b > a + 1e-9:
                    ax.axhspan(a, b, color="#9e9e9e", alpha=0.6, lw=0)
                    ax.axhline(b if a == 0.0 else a, color="black", ls="--", lw=0.8)
            title = (f"{f.target} {f.face}: {'not asked' if share is None else f'{100 * share:.0f} % asked'}, "
                     f"whole {100 * whole:.0f} %")
        ax.set_title(title, fontsize=9, color="black" if share is None or share >= 0.95 else UNSEEN)
        ax.set_xlabel(("along (m)" if f.kind != "roof" else "east (m)")
                      + (f", drawn x{stretch:.1f} wide" if stretch > 1.0 else ""), fontsize=7)
        ax.set_ylabel("up (m)" if f.kind != "roof" else "north (m)", fontsize=7)
        ax.tick_params(labelsize=7)
    r = j.report
    ph = r["photos"]
    ax = fig.add_subplot(grid[rows, :])
    matched = [x for x in ph["list"] if "planned_index" in x]
    if matched:
        idx = np.array([x["planned_index"] for x in matched])
        pos = np.array([x["position_error_m"] for x in matched])
        ang = np.array([x["pointing_error_deg"] for x in matched])
        ax.bar(idx - 0.2, pos, width=0.4, color=PHOTO, label="position error (m)")
        ax.axhline(MAX_POSITION_ERROR_M, color=PHOTO, ls="--", lw=1, label=f"{MAX_POSITION_ERROR_M:g} m")
        ax2 = ax.twinx()
        ax2.bar(idx + 0.2, ang, width=0.4, color="#ef6c00", label="pointing error (deg)")
        ax2.axhline(MAX_POINTING_ERROR_DEG, color="#ef6c00", ls=":", lw=1.5, label=f"{MAX_POINTING_ERROR_DEG:g} deg")
        ax.set_ylim(0, max(1.2 * MAX_POSITION_ERROR_M, float(pos.max()) * 1.1))
        ax2.set_ylim(0, max(1.2 * MAX_POINTING_ERROR_DEG, float(ang.max()) * 1.1))
        ax2.set_ylabel("pointing error (deg)", fontsize=8)
        for m in ph["missing"]:
            ax.axvline(m["planned_index"], color=UNSEEN, lw=1.5, alpha=0.7)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left", ncol=4)
        ax.set_xlabel("planned photo" + (" (red lines: missing)" if ph["missing"] else ""), fontsize=8)
        ax.set_ylabel("position error (m)", fontsize=8)
    else:
        ax.axis("off")
        ax.text(0.5, 0.5, "no photo matched to the plan's: coverage and GSD only" if not ph["judged_against_plan"]
                else "no photo matched", ha="center", va="center", fontsize=11)
    cov = r["coverage"]
    verdict = "PASSED" if r["passed"] else "FAILED: " + ", ".join(c["name"] for c in r["checks"] if not c["passed"])
    whole = (f"; grey: not asked (the whole: {100 * cov['whole']['covered_share']:.1f} %)" if cov.get("unasked") else "")
    fig.suptitle(f"Inspection: {100 * cov['overall_share']:.1f} % of the asked faces covered at {r['gsd_cm_px_asked']:.3g} "
                 f"cm/px x {r['gsd_tolerance']:g} (as planned {100 * cov['as_planned_share']:.1f} %); photos {ph['matched']}/"
                 f"{ph['planned']} matched, {ph['taken']} taken\ngreen: covered; amber: seen only coarser; red: unseen{whole}."
                 f"  {verdict}",
                 fontsize=10, color="black" if r["passed"] else UNSEEN)
    return fig
