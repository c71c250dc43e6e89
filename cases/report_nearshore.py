"""The report's nearshore and loads figures: the particle snapshots with the water inside the
buildings, force histories, probes, the structure, time per step and the resolution section
(the offshore ones and the shared plotting helpers are cases.report_figures')."""
from __future__ import annotations

import io
import pathlib

import numpy as np

from . import snapshots as _snapshots
from .report_figures import MAX_EMBED_WIDTH, MAX_POINTS, SNAPSHOTS, Figure, Table, _fmt, _open, _plt, _png
from .snapshots import _particle_files, _read_particles


def _subsample_note(frames) -> str:
    """Caption sentence naming the frames read subsampled, empty when all were read whole."""
    cut = [f for f in frames if f.stride > 1]
    if not cut:
        return ""
    each = ", ".join(f"1 in {f.stride} of {f.total:,} at t = {f.time:.4g} s" for f in cut)
    return (f" Subsampled on reading (at most {_snapshots.READ_CAP:,} particles per saved time): {each}; "
            "particle counts and volumes there are estimates (count read × stride).")


def _rect(ax, lo, hi, style, lw):
    (x0, y0), (x1, y1) = lo[:2], hi[:2]
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], style, lw=lw, zorder=3)


def _draw_building(ax, b, dim: int) -> None:
    """Outer and inner wall faces and inner walls in red, openings (doors) in cyan, in the
    view's two coordinates: plan (x, y) in 3D, side (x, z) in 2D."""
    w = b.wall
    _rect(ax, b.min, b.max, "r-", 1.2)
    _rect(ax, [v + w for v in b.min], [v - w for v in b.max], "r-", 0.7)
    for iw in b.inner_walls:
        _rect(ax, iw["min"], iw["max"], "r-", 0.7)
    up = 1 if dim == 2 else None                  # 2D: the second coordinate is z
    for o in b.openings:
        f, lo, hi = o["face"], o["min"], o["max"]
        if f in ("west", "east"):
            x = b.min[0] if f == "west" else b.max[0]
            ax.plot([x, x], [lo[1], hi[1]], "c-", lw=3, zorder=4)
        elif f in ("south", "north") and up is None:
            y = b.min[1] if f == "south" else b.max[1]
            ax.plot([lo[0], hi[0]], [y, y], "c-", lw=3, zorder=4)
        elif f == "roof" and up is not None:
            ax.plot([lo[0], hi[0]], [b.max[1]] * 2, "c-", lw=3, zorder=4)


def _fig_snapshots(scene, out, summary):
    from .resolution import inner_box
    groups = _particle_files(out)
    near = scene.nearshore
    if not groups or near is None:
        return []
    plt = _plt()
    picks = sorted(set(np.round(np.linspace(0, len(groups) - 1, min(SNAPSHOTS, len(groups))))
                       .astype(int).tolist()))
    frames = [_read_particles(groups[k]) for k in picks]
    dim = frames[0].position.shape[1]
    lo, hi = np.array(near.domain_min, float), np.array(near.domain_max, float)
    ax_x, ax_y = (0, 1)            # plan view x-y in 3D, side view x-z in 2D (points are [x, z])
    pad0 = 4 * near.spacing                       # the walls lie just outside the domain
    view = [lo[0] - pad0, hi[0] + pad0, lo[1] - pad0, hi[1] + pad0]
    if dim == 3 and near.buildings:
        bl = np.min([b.min[:2] for b in near.buildings], axis=0)
        bh = np.max([b.max[:2] for b in near.buildings], axis=0)
        pad = np.maximum(0.4 * (bh - bl), 6 * near.spacing)
        view = [max(bl[0] - pad[0], lo[0]), min(bh[0] + pad[0], hi[0]),
                max(bl[1] - pad[1], lo[1]), min(bh[1] + pad[1], hi[1])]
    rng = np.random.default_rng(0)
    speeds = [np.linalg.norm(f.velocity[f.kind == 0], axis=1) for f in frames]
    allsp = np.concatenate(speeds) if speeds else np.zeros(1)
    vmax = float(np.percentile(allsp, 99)) if allsp.size else 1.0
    ratio = (view[3] - view[2]) / max(view[1] - view[0], 1e-30)
    flat = ratio < 0.2                  # a long, shallow slice: one wide column, stretched
    ncol = 2 if len(frames) > 1 and not flat else 1
    nrow = int(np.ceil(len(frames) / ncol))
    if flat:
        pw, ph = 9.6, 1.7
    else:
        ph = float(np.clip(4.4 * ratio, 1.6, 5.0))
        pw = float(np.clip(ph / ratio + 0.8, 2.8, 4.8))   # tall views need narrower panels
    stretch = ((ph - 0.4) / (pw - 0.9)) / ratio       # vertical exaggeration of a flat view
    fig, axes = plt.subplots(nrow, ncol, figsize=(pw * ncol + 1.2, ph * nrow + 0.9),
                             squeeze=False, sharex=True, sharey=True)
    sc = None
    rows = []
    for i, (frame, sp) in enumerate(zip(frames, speeds)):
        ax = axes[i // ncol, i % ncol]
        t, pos, kind, stride = frame.time, frame.position, frame.kind, frame.stride
        fluid = kind == 0
        pf = pos[fluid]
        inview = ((pf[:, ax_x] >= view[0]) & (pf[:, ax_x] <= view[1]) &
                  (pf[:, ax_y] >= view[2]) & (pf[:, ax_y] <= view[3]))
        idx = np.flatnonzero(inview)
        if idx.size > MAX_POINTS:
            idx = np.sort(rng.choice(idx, MAX_POINTS, replace=False))
        # a marker about one particle spacing across (points^2)
        pts_per_m = min((pw - 0.9) * 72 / (view[1] - view[0]),
                        (ph - 0.4) * 72 / (view[3] - view[2]))
        size = float(np.clip((0.9 * near.spacing * pts_per_m) ** 2, 0.05, 40.0))
        if dim == 3:
            idx = idx[np.argsort(pf[idx, 2])]        # the top of the water column drawn last
        else:
            walls = np.flatnonzero(kind == 1)
            if walls.size > MAX_POINTS // 2:
                walls = rng.choice(walls, MAX_POINTS // 2, replace=False)
            ax.scatter(pos[walls, 0], pos[walls, 1], s=size, c="0.6", lw=0)
        sc = ax.scatter(pf[idx, ax_x], pf[idx, ax_y], c=sp[idx], s=size, lw=0, cmap="viridis",
                        vmin=0, vmax=vmax or 1.0)
        for olo, ohi in near.obstacles:
            (x0, y0), (x1, y1) = olo[:2], ohi[:2]
            ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k-", lw=0.8)
        for b in near.buildings:
            _draw_building(ax, b, dim)
            inner_lo, inner_hi = inner_box(b, dim)
            inside = np.all((pos[fluid] > inner_lo) & (pos[fluid] < inner_hi), axis=1)
            n_in = int(inside.sum()) * stride
            rows.append([b.name, _fmt(t), _fmt(n_in), _fmt(n_in * near.spacing ** dim)])
        about = "≈" if stride > 1 else ""
        ax.set_title(f"t = {t:.4g} s  ({about}{int(fluid.sum()) * stride:,} fluid)", fontsize=9)
        ax.set_xlim(view[0], view[1])
        ax.set_ylim(view[2], view[3])
        ax.set_aspect(stretch if flat else "equal")
    for j in range(len(frames), nrow * ncol):
        axes[j // ncol, j % ncol].axis("off")
    for a in axes[-1]:
        a.set_xlabel("x (m)")
    for a in axes[:, 0]:
        a.set_ylabel("y (m)" if dim == 3 else "z (m)")
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    cax = fig.add_axes((0.91, 0.15, 0.018, 0.7), label="<colorbar>")
    fig.colorbar(sc, cax=cax, label="speed (m/s)")
    if flat:
        view_kind_extra = f", vertical exaggeration x{stretch:.1f}"
    else:
        view_kind_extra = ""
    view_kind = ("plan view (x-y)" + (" near the buildings" if near.buildings else "") +
                 ", fluid particles coloured by speed, the highest drawn on top" if dim == 3 else
                 "side view (x-z), fluid coloured by speed, wall particles grey") + view_kind_extra
    items = [Figure("snapshots", "Water inside the buildings" if near.buildings else
                    "Particle snapshots", f"particles/step_*.h5 at {len(frames)} "
                    f"of {len(groups)} saved times: {view_kind}"
                    + ("; red: building walls (outer and inner faces, inner walls), cyan: openings"
                       if near.buildings else "")
                    + ("; black: obstacles" if near.obstacles else "")
                    + f". At most {MAX_POINTS:,} particles per panel." + _subsample_note(frames),
                    _png(fig))]
    if rows:
        rows.sort(key=lambda r: r[0])             # stable: per building, in time order
        unit = "m³" if dim == 3 else "m² per m width"
        estimated = " (estimated from a subsample)" if any(f.stride > 1 for f in frames) else ""
        items.append(Table("Water inside buildings" + estimated,
                           ["building", "t (s)", "fluid particles", f"volume ({unit})"], rows))
    return items


def _fig_forces(scene, out, summary):
    p = out / "probes.nc"
    if not p.exists():
        return []
    with _open(p) as ds:
        if "force" not in ds or ds.sizes.get("face", 0) == 0:
            return []
        t = ds["time"].values.astype(float)
        F = ds["force"].values.astype(float)
        faces = [str(f) for f in ds["face"].values]
        unit = ds["force"].attrs.get("units", "N")
    qs, peak = {}, {}
    if (out / "loads.nc").exists():
        with _open(out / "loads.nc") as L:
            for k, f in enumerate(str(f) for f in L["face"].values):
                qs[f], peak[f] = float(L["quasi_static"].values[k]), float(L["raw_peak"].values[k])
    plt = _plt()
    by_building: dict[str, list[int]] = {}
    for k, f in enumerate(faces):
        by_building.setdefault(f.split(".")[0], []).append(k)
    n = len(by_building)
    fig, axes = plt.subplots(n, 1, figsize=(10.0, 2.9 * n + 0.4), squeeze=False)
    quiet = 0
    for ax, (b, ks) in zip(axes[:, 0], by_building.items()):
        colors = plt.get_cmap("tab10" if len(ks) <= 10 else "tab20")
        c = 0
        for k in ks:
            if not np.any(np.nan_to_num(F[:, k])):
                quiet += 1
                continue
            col = colors(c % colors.N)
            c += 1
            ax.plot(t, F[:, k], lw=0.9, color=col, label=faces[k][len(b) + 1:] or faces[k])
            if faces[k] in qs:
                ax.axhline(qs[faces[k]], color=col, ls="--", lw=0.9)
                ax.axhline(peak[faces[k]], color=col, ls=":", lw=0.9)
        ax.set_title(f"{b}", fontsize=9)
        ax.set_ylabel(f"force ({unit})")
        ax.grid(alpha=0.3)
        if c:
            ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    cap = ("probes.nc force(time, face), one panel per building; dashed: quasi-static load, "
           "dotted: raw peak (loads.nc)." + (f" {quiet} face(s) never loaded are not drawn."
                                              if quiet else ""))
    return [Figure("forces", "Force histories per wall", cap, _png(fig))]


def _fig_probes(scene, out, summary):
    p = out / "probes.nc"
    if not p.exists():
        return []
    with _open(p) as ds:
        if ds.sizes.get("probe", 0) == 0:
            return []
        t = ds["time"].values.astype(float)
        names = [str(n) for n in ds["probe"].values]
        P, W = ds["pressure"].values.astype(float), ds["water_level"].values.astype(float)
    use_p = [k for k in range(len(names)) if np.isfinite(P[:, k]).any()]
    use_w = [k for k in range(len(names)) if np.isfinite(W[:, k]).any() and k not in use_p]
    panels = [(use_p, P, "pressure (Pa)"), (use_w, W, "water level (m)")]
    panels = [pn for pn in panels if pn[0]]
    if not panels:
        return []
    plt = _plt()
    fig, axes = plt.subplots(len(panels), 1, figsize=(9.5, 2.5 * len(panels) + 0.4),
                             sharex=True, squeeze=False)
    for ax, (ks, A, lab) in zip(axes[:, 0], panels):
        for k in ks:
            ax.plot(t, A[:, k], lw=0.9, label=names[k])
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return [Figure("probes", "Probe series", "probes.nc: pressure and water-level probes of "
                   "the scene.", _png(fig))]


def _embed_png(path: pathlib.Path) -> bytes:
    """The PNG's bytes, scaled down to MAX_EMBED_WIDTH px wide when larger."""
    data = path.read_bytes()
    from PIL import Image
    with Image.open(io.BytesIO(data)) as im:
        im.load()
        if im.width <= MAX_EMBED_WIDTH:
            return data
        h = int(round(im.height * MAX_EMBED_WIDTH / im.width))
        buf = io.BytesIO()
        im.resize((MAX_EMBED_WIDTH, h), Image.LANCZOS).save(buf, format="PNG", optimize=True)
        return buf.getvalue()


def _fig_structure(scene, out, summary):
    items = []
    for p in sorted(out.glob("structure_*.png")):
        items.append(Figure(p.stem, f"Deformed building {p.stem[len('structure_'):]}",
                            f"{p.name} from the loads stage: the deformed building coloured "
                            "by von Mises stress.", _embed_png(p)))
    loads = (summary.get("stages") or {}).get("loads") or {}
    rows = [[b, _fmt(d.get("t_star")), _fmt(d.get("displacement_max_m")),
             _fmt(d.get("von_mises_max_pa")), _fmt(d.get("reaction_n")),
             # a building reached but not loaded says so rather than show a zero response
             d.get("reason") if d.get("loaded") is False else _fmt(d.get("applied_n"))]
            for b, d in (loads.get("buildings") or {}).items()]
    if rows:
        items.append(Table("Structural response",
                           ["building", "t* (s)", "max displacement (m)", "max von Mises (Pa)",
                            "base reaction (N)", "applied load (N)"], rows))
    return items


def _fig_time_per_step(scene, out, summary):
    st = (summary.get("stages") or {}).get("nearshore") or {}
    tps, npart = st.get("time_per_step"), st.get("particles")
    if not tps or not npart:
        return []
    t, N = np.asarray(tps, float), np.asarray(npart, float)
    n = min(len(t), len(N))
    t, N = t[:n], N[:n]
    ok = (t > 0) & (N > 0)
    # steps far above the median (numba compilation, a checkpoint write) are not the trend
    spike = ok & (t > 10 * np.median(t[ok])) if ok.any() else ok
    ok &= ~spike
    top = 1.15 * float(np.percentile(t[ok], 99.5)) * 1e3 if ok.any() else None
    grows = ok.sum() >= 2 and np.ptp(N[ok]) > 0.01 * np.mean(N[ok])
    # an exponent fitted over less than a factor 1.5 in N is noise, not a trend
    fit = grows and N[ok].max() >= 1.5 * N[ok].min()
    plt = _plt()
    fig, axes = plt.subplots(1, 2 if grows else 1, figsize=(10.5 if grows else 7.5, 3.6),
                             squeeze=False)
    cap = "summary.json nearshore time_per_step and particles."
    if grows:
        ax = axes[0, 0]
        ax.scatter(N[ok], t[ok] * 1e3, s=3, alpha=0.3, lw=0, label="steps")
        edges = np.linspace(N[ok].min(), N[ok].max(), 21)
        which = np.clip(np.digitize(N[ok], edges) - 1, 0, 19)
        med = [(np.median(N[ok][which == k]), np.median(t[ok][which == k]))
               for k in range(20) if np.any(which == k)]
        ax.plot(*np.array(med).T * [[1.0], [1e3]], "ko-", ms=3, lw=1, label="median per N bin")
        ns = np.linspace(N[ok].min(), N[ok].max(), 50)
        if fit:
            b, a = np.polyfit(np.log(N[ok]), np.log(t[ok]), 1)
            ax.plot(ns, np.exp(a) * ns ** b * 1e3, "r-", lw=1.2, label=f"fit t ~ N^{b:.2f}")
            c = np.median(t[ok] / N[ok])
            ax.plot(ns, c * ns * 1e3, "k--", lw=0.8, label="t ∝ N")
            cap += f" Least-squares growth exponent b = {b:.3f} (log t = a + b log N)."
        else:
            cap += (f" N spans only {N[ok].min():,.0f} to {N[ok].max():,.0f} (less than a factor "
                    "1.5): no growth exponent is fitted.")
        ax.legend(fontsize=8)
        ax.set_xlabel("particles N")
        ax.set_ylabel("wall time per step (ms)")
        ax.set_ylim(0, top)
        ax.grid(alpha=0.3)
    else:
        cap += f" The particle count stayed at {int(np.median(N)):,}."
    if spike.any():
        cap += (f" {int(spike.sum())} step(s) above 10x the median time are left out (fit, "
                "medians) and clipped in the plot.")
    ax2 = axes[0, -1]
    ax2.plot(np.arange(n), N, "b-", lw=1)
    ax2.set_xlabel("step")
    ax2.set_ylabel("particles N", color="b")
    ax3 = ax2.twinx()
    ax3.plot(np.arange(n), t * 1e3, "r-", lw=0.5, alpha=0.7)
    ax3.set_ylabel("time per step (ms)", color="r")
    if top:
        ax3.set_ylim(0, top)
    fig.tight_layout()
    return [Figure("time_per_step", "Time per step against particle count", cap, _png(fig))]


def _fig_other(scene, out, summary):
    """PNGs the stages wrote that the figures above do not redraw (e.g. front.png)."""
    skip = {"eta_max.png"}
    return [Figure(f"stage_{p.stem}", p.name, f"{p.name}, written by the run.", _embed_png(p))
            for p in sorted(out.glob("*.png"))
            if p.name not in skip and not p.name.startswith("structure_")]


def _resolution(scene, out, summary):
    """What this run says of its own resolution and, where the scene ships a spacing study
    (cases.resolution), how far its figures are from the finest studied spacing."""
    from . import resolution as R
    near = scene.nearshore
    if near is None:
        return []
    dp = near.spacing
    inside = R.water_inside(scene, out)
    rows = [["particle spacing dp (m)", _fmt(dp)]]
    nst = (summary.get("stages") or {}).get("nearshore") or {}
    if "dt_min" in nst:
        rows.append(["time step (s)", f"{_fmt(nst['dt_min'])} – {_fmt(nst.get('dt_max'))}"])
    for name, v in inside.items():
        rows.append([f"water inside {name} at its fullest (t = {_fmt(v['t'])} s)",
                     f"mean depth {_fmt(v['depth_m'])} m = {_fmt(v['depth_m'] / dp)} dp "
                     f"({_fmt(v['volume'])} m³)" if near.dimension == 3 else
                     f"mean depth {_fmt(v['depth_m'])} m = {_fmt(v['depth_m'] / dp)} dp"])
    lb = ((summary.get("stages") or {}).get("loads") or {}).get("buildings") or {}
    for name, b in lb.items():
        h = b.get("h_max_front_m")
        if h:
            rows.append([f"flow depth in front of {name} at most", f"{_fmt(h)} m = "
                         f"{_fmt(h / dp)} dp"])
    items = [Table("This run's resolution", ["", ""], rows)]
    path = R.study_file(scene)
    if path is None:
        items.append(Table("How far from converged", [""], [[
            f"One run cannot measure its own error, and no study ships with this scene. "
            f"`sojo study {scene.name} --vary {R.SPACING_KEY}={dp:g},{0.8 * dp:.3g},"
            f"{0.65 * dp:.3g}` measures how its figures move with the spacing."]]))
        return items
    how, study = R.read_study(path)
    conv = R.convergence(study, dp)
    if not conv:
        return items
    studied = {c["quantity"]: c["here"] for c in conv if c["here"] is not None}
    finest = conv[0]["finest_spacing"]
    qrows = []
    for c in conv:
        qrows.append([c["quantity"], _fmt(c["here"]), _fmt(c["finest"]),
                      "–" if c["change_here"] is None else f"{100 * c['change_here']:.3g} %",
                      "–" if c["change_last"] is None else f"{100 * c['change_last']:.3g} %",
                      "converged" if c["converged"] else
                      "not converged" if c["affected"] else "the same at every spacing"])
    spacings = ", ".join(_fmt(r[R.SPACING_KEY]) for r in study)
    items.append(Table(f"How far from converged: the scene's spacing study ({path.name}: "
                       f"{how or 'sojo study'}; spacings {spacings} m)",
                       ["quantity", f"at dp = {_fmt(dp)}" + ("" if studied else " (not studied)"),
                        f"at the finest, {_fmt(finest)}", "change to the finest",
                        "change between the two finest",
                        f"within {100 * R.CONVERGED_WITHIN:g} %"], qrows))
    ok = [c for c in conv if c["converged"]]
    moved = [c for c in conv if c["affected"]]
    mine = {f"inside_{k}_m": v["depth_m"] for k, v in inside.items()}
    pairs = [(k, v, studied[k]) for k, v in mine.items() if k in studied]
    same = [f"{k}: this run {_fmt(v)}, the study {_fmt(w)}" for k, v, w in pairs]
    agree = all(abs(v - w) <= 1e-6 * max(abs(w), 1e-12) for _, v, w in pairs)
    verdict = (f"{len(ok)} of the {len(moved)} quantities the spacing moves are within "
               f"{100 * R.CONVERGED_WITHIN:g} % both from this spacing to the finest and "
               f"between the two finest studied; the others are not converged at "
               f"dp = {_fmt(dp)} m" + (f" ({len(conv) - len(moved)} more are the same at every "
                                        "spacing)." if len(moved) < len(conv) else "."))
    if same:
        verdict += " The study's row at this spacing against this run (" + "; ".join(same) + \
            ("): the same run." if agree else "): they differ, so the study was made with other "
             "settings than this run's and does not describe it.")
    items.append(Table("Verdict", [""], [[verdict]]))
    return items
