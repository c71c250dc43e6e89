"""The run report: report.md and a self-contained report.html for one output folder.

Everything is read back from the files of DESIGN.md section 3 (offshore.nc, gauges.nc,
boundary.nc, inundation.nc, particles/step_*.h5, probes.nc, loads.nc, structure_*.png) and
from the run's summary, so the report shows what the run wrote, not what it meant to write.
A figure appears only when its source file exists.

report.html carries every figure as a base64 PNG data URI with inline CSS and no external
resource, so the one file can be mailed or archived. An inline script writes
``data-loaded="N/M"`` on <body> once the page has loaded (N of M images decoded with a
non-zero natural width) and ``data-natural-widths`` (each image's decoded width, px): the
browser test reads them from the dumped DOM. report.md links the
same figures as PNG files in ``report_figures/``. Every file is written to ``NAME.part``
first and then renamed, like the pipeline's other outputs.

Quantities derived here (not in the files):
- water inside a building: the fluid particles whose position lies inside the building's
  inner box (min + wall, max - wall in plan and below the roof, from its base up: the ground
  is its floor); volume V = N dp^dim (m^3 in 3D, m^2 per metre in 2D);
- resolution and convergence (cases.resolution): the fullest mean depth of water inside
  each building and the flow depth in front of each loaded one, in particle spacings; with a
  spacing study shipped beside the scene file (``<stem>_study.csv``) each quantity's change
  from this run's spacing to the finest studied and between the two finest;
- growth exponent of the time per step: the slope b of the least-squares fit
  log t_step = a + b log N over the steps (b < 1: time grows more slowly than the count).
"""
from __future__ import annotations

import base64
import datetime
import html
import os
import pathlib
from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass, field

from .report_figures import (Figure, Table, _fig_boundary, _fig_eta_max, _fig_gauges,
                             _fig_inundation, _fmt)
from .report_nearshore import (_fig_forces, _fig_other, _fig_probes, _fig_snapshots,
                               _fig_structure, _fig_time_per_step, _resolution)

FIGURE_DIR = "report_figures"


@dataclass
class Section:
    title: str
    items: list = field(default_factory=list)


# -- entry point ------------------------------------------------------------------------------
def write_report(scene, out_dir, summary: Mapping) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``report.md`` and ``report.html`` into ``out_dir``; returns their paths.

    scene: the run's :class:`cases.scene.Scene`; summary: the summary dict the pipeline builds
    (the body of summary.json). Figures that fail to draw are listed in a "Warnings" section
    instead of stopping the run, which has already produced its outputs; a mutable summary
    gets a ``report`` block (file names, figure count, HTML size, warnings).
    """
    out = pathlib.Path(out_dir)
    if not out.is_dir():
        raise ValueError(f"out_dir={str(out)!r}: must be an existing folder "
                         "(a run's output folder)")
    if not isinstance(summary, Mapping):
        raise ValueError(f"summary={type(summary).__name__}: must be a mapping (the body of "
                         "summary.json)")
    sections = [Section("Run", _header_tables(scene, summary))]
    warnings: list[str] = []
    for title, maker in _MAKERS:
        try:
            items = maker(scene, out, summary)
        except Exception as err:        # a broken figure must not hide the others
            warnings.append(f"{title}: could not be drawn ({type(err).__name__}: {err})")
            continue
        if items:
            sections.append(Section(title, items))
    shown = [str(w) for w in summary.get("warnings", ())] + warnings   # the run's, then ours
    if shown:                                      # right under the header, where they are seen
        table = Table("Warnings", ["message"], [[w] for w in shown])
        sections.insert(1, Section("Warnings", [table]))
    figs = [it for s in sections for it in s.items if isinstance(it, Figure)]
    fig_dir = out / FIGURE_DIR
    if figs:
        fig_dir.mkdir(exist_ok=True)
        for f in figs:
            _atomic_write(fig_dir / f"{f.key}.png", f.png)
    title = f"sojo run report: {scene.name}"
    md_path, html_path = out / "report.md", out / "report.html"
    _atomic_write(md_path, _render_md(title, scene, sections).encode())
    _atomic_write(html_path, _render_html(title, scene, sections).encode())
    if isinstance(summary, MutableMapping):       # summary.json is written after the report
        summary["report"] = {"md": md_path.name, "html": html_path.name, "figures": len(figs),
                             "html_bytes": html_path.stat().st_size, "warnings": warnings}
    return md_path, html_path


def _atomic_write(path: pathlib.Path, data: bytes) -> None:
    part = path.with_name(path.name + ".part")
    part.write_bytes(data)
    os.replace(part, path)


# -- header -----------------------------------------------------------------------------------
def _header_tables(scene, summary: Mapping) -> list:
    items = []
    stages = summary.get("stages", {}) or {}
    run_rows = [["scene", scene.name], ["description", scene.description or "–"],
                ["scene file", summary.get("scene_file") or "–"],
                ["duration (s)", _fmt(scene.duration)], ["outputs", ", ".join(scene.outputs)],
                ["report written", datetime.datetime.now().isoformat(timespec="seconds")]]
    if "wall_s" in summary:
        run_rows.append(["total wall time (s)", _fmt(summary["wall_s"])])
    m = summary.get("machine")
    if isinstance(m, Mapping):
        run_rows.append(["machine", _fmt(m)])
    if "failed" in summary:
        run_rows.append(["FAILED", _fmt(summary["failed"])])
    items.append(Table("Scene", ["", ""], run_rows))

    rows = []
    order = [k for k in ("offshore", "nearshore", "loads") if k in stages]
    for name, st in ((k, stages[k]) for k in order + [k for k in stages if k not in order]):
        ran = bool(st.get("ran"))
        dt = (f"{_fmt(st['dt_min'])} – {_fmt(st['dt_max'])}" if "dt_min" in st and "dt_max" in st
              else "–")
        parts = st.get("particles_max")
        if parts is None and "particles_start" in st:
            parts = st["particles_start"]
        reason = st.get("reason", "")
        if not ran and "estimated_saving_s" in st:
            reason += f" (saves ~{_fmt(st['estimated_saving_s'])} s)"
        rows.append([name, "ran" if ran else "skipped", reason or "–", _fmt(st.get("wall_s")),
                     _fmt(st.get("cells")), _fmt(parts), _fmt(st.get("steps")), dt,
                     _fmt(st.get("mass_error"))])
    items.append(Table("Stages", ["stage", "status", "reason", "wall (s)", "cells",
                                  "particles (max)", "steps", "dt range (s)", "mass error"], rows))

    levels = (stages.get("offshore") or {}).get("levels")
    if levels:                                      # nested offshore grids, base first
        items.append(Table("Offshore levels (nested grids, two-way)",
                           ["level", "parent", "ratio", "dx (m)", "cells", "steps",
                            "dt range (s)", "wall (s)", "cell-updates/s", "eta_max (m)",
                            "file"],
                           [[lv["name"], lv.get("parent") or "–", _fmt(lv.get("ratio")),
                             _fmt(lv.get("dx")), _fmt(lv.get("cells")), _fmt(lv.get("steps")),
                             f"{_fmt(lv.get('dt_min'))} – {_fmt(lv.get('dt_max'))}",
                             _fmt(lv.get("wall_s")), _fmt(lv.get("cell_updates_per_s")),
                             _fmt(lv.get("eta_max_m")), lv.get("output", "–")]
                            for lv in levels]))
    eff = summary.get("effects", {}) or {}
    if eff:
        items.append(Table("Effects", ["effect", "on", "reason"],
                           [[k, "on" if e.get("on") else "off", e.get("reason", "–")]
                            for k, e in eff.items()]))
    coup = summary.get("coupling")
    if isinstance(coup, Mapping) and coup:
        first = [k for k in coup if k.startswith("volume")]
        keys = first + [k for k in coup if k not in first]
        items.append(Table("Coupling (hand-over books)", ["quantity", "value"],
                           [[k.replace("_", " "), _fmt(coup[k])] for k in keys]))
    checks = summary.get("checks", {}) or {}
    if checks:
        rows = []
        for name, c in checks.items():
            err, tol = c.get("error"), c.get("tolerance")
            passed = c.get("passed")
            if passed is None and err is not None and tol is not None:
                passed = err <= tol
            rows.append([name, c.get("quantity", "–"), c.get("reference", "–"), _fmt(err),
                         _fmt(tol), "PASS" if passed else "FAIL"])
        items.append(Table("Reference checks", ["check", "quantity", "reference", "error",
                                                "tolerance", "result"], rows, status_column=5))
    return items


# -- figure helpers ---------------------------------------------------------------------------
_MAKERS = [
    ("Offshore: maximum water level", _fig_eta_max),
    ("Offshore: gauges", _fig_gauges),
    ("Coupling: boundary series", _fig_boundary),
    ("Inundation of the site", _fig_inundation),
    ("Nearshore particles", _fig_snapshots),
    ("Loads: force histories", _fig_forces),
    ("Nearshore probes", _fig_probes),
    ("Structure", _fig_structure),
    ("Resolution and convergence", _resolution),
    ("Performance", _fig_time_per_step),
    ("Other figures", _fig_other),
]


# -- rendering --------------------------------------------------------------------------------
def _md_table(t: Table) -> str:
    def cell(v):
        return str(v).replace("|", "\\|").replace("\n", " ")
    head = t.columns if any(t.columns) else [""] * max(len(t.columns), 1)
    lines = ["| " + " | ".join(cell(c) for c in head) + " |",
             "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in t.rows]
    return f"**{t.title}**\n\n" + "\n".join(lines) + "\n"


def _render_md(title, scene, sections) -> str:
    parts = [f"# {title}\n"]
    if scene.description:
        parts.append(f"{scene.description}\n")
    for s in sections:
        parts.append(f"## {s.title}\n")
        for it in s.items:
            if isinstance(it, Table):
                parts.append(_md_table(it))
            else:
                parts.append(f"![{it.title}]({FIGURE_DIR}/{it.key}.png)\n\n*{it.caption}*\n")
    return "\n".join(parts)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;
max-width:1060px;padding:12px 24px 40px;color:#1d2330;background:#fff;line-height:1.4}
h1{font-size:1.6em;border-bottom:3px solid #1f5f99;padding-bottom:4px}
h2{font-size:1.25em;margin-top:1.8em;color:#1f5f99;border-bottom:1px solid #d0d7e2}
h3{font-size:1em;margin:1.1em 0 .3em}
table{border-collapse:collapse;margin:.3em 0 1em;font-size:.86em}
th,td{border:1px solid #ccd3dd;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#eef2f7}
tr:nth-child(even) td{background:#fafbfd}
td.pass{color:#0a7a2f;font-weight:bold}td.fail{color:#b3141b;font-weight:bold}
figure{margin:.6em 0 1.4em}figure img{max-width:100%;height:auto;border:1px solid #e3e7ee}
figcaption{font-size:.85em;color:#505a6b;margin-top:.2em}
nav{font-size:.85em;margin:.5em 0 1em}nav a{margin-right:1em;color:#1f5f99}
"""

_SCRIPT = """
window.addEventListener("load", function () {
  var im = document.images, ok = 0, w = [];
  for (var i = 0; i < im.length; i++) {
    if (im[i].complete && im[i].naturalWidth > 0) ok++;
    w.push(im[i].naturalWidth);
  }
  document.body.setAttribute("data-loaded", ok + "/" + im.length);
  document.body.setAttribute("data-natural-widths", w.join(","));
});
"""


def _html_table(t: Table) -> str:
    e = html.escape
    out = [f"<h3>{e(t.title)}</h3><table>"]
    if any(t.columns):
        out.append("<tr>" + "".join(f"<th>{e(str(c))}</th>" for c in t.columns) + "</tr>")
    for r in t.rows:
        cells = []
        for k, v in enumerate(r):
            cls = ""
            if k == t.status_column:
                cls = ' class="pass"' if v == "PASS" else ' class="fail"'
            cells.append(f"<td{cls}>{e(str(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _render_html(title, scene, sections) -> str:
    e = html.escape
    body = [f"<h1>{e(title)}</h1>"]
    if scene.description:
        body.append(f"<p>{e(scene.description)}</p>")
    body.append("<nav>" + "".join(f'<a href="#s{i}">{e(s.title)}</a>'
                                  for i, s in enumerate(sections)) + "</nav>")
    for i, s in enumerate(sections):
        body.append(f'<h2 id="s{i}">{e(s.title)}</h2>')
        for it in s.items:
            if isinstance(it, Table):
                body.append(_html_table(it))
            else:
                b64 = base64.b64encode(it.png).decode("ascii")
                body.append(f'<figure><h3>{e(it.title)}</h3><img alt="{e(it.title)}" '
                            f'src="data:image/png;base64,{b64}"><figcaption>{e(it.caption)}'
                            "</figcaption></figure>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width\"><title>{e(title)}</title>"
            f"<style>{_CSS}</style><script>{_SCRIPT}</script></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")
