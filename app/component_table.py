"""The per-component table (HTML): colour, weight, mean position, mean orientation as
roll/pitch/yaw, 1-sigma position (mm) and angle (degrees). Plain Python, no viser."""

from __future__ import annotations

import html

import numpy as np

from .drawing import ComponentGlyphs
from .readouts import rpy_deg


def component_rows(glyphs: ComponentGlyphs) -> list[dict]:
    """One dict per component: ``k, color (r, g, b), weight, position (3,) m or None,
    rpy (3,) degrees or None, sigma_mm (widest 1σ, mm) or None, sigma_deg or None``."""
    rows = []
    for k in range(len(glyphs.weights)):
        row = {"k": k, "color": tuple(int(c) for c in glyphs.colors[k]),
               "weight": float(glyphs.weights[k]), "position": None, "rpy": None,
               "sigma_mm": None, "sigma_deg": None}
        if glyphs.cov_position is not None:
            row["position"] = glyphs.centers[k]
            row["sigma_mm"] = 1000.0 * float(np.sqrt(max(np.linalg.eigvalsh(
                glyphs.cov_position[k])[-1], 0.0)))
        if glyphs.wxyz is not None:
            row["rpy"] = rpy_deg(glyphs.wxyz[k])
            row["sigma_deg"] = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(
                glyphs.cov_rotation[k])[-1], 0.0))))
        rows.append(row)
    return rows


def _fmt(v, spec: str) -> str:
    if v is None:
        return "–"
    if np.ndim(v):
        return ", ".join(format(float(x), spec) for x in v)
    return format(float(v), spec)


def table_html(glyphs: ComponentGlyphs, highlight: int | None = None) -> str:
    """The table; the ``highlight`` row is bold on a pale background."""
    head = ("<tr><th></th><th>#</th><th>weight</th><th>mean x, y, z (m)</th>"
            "<th>roll, pitch, yaw (°)</th><th>1σ (mm)</th><th>1σ (°)</th></tr>")
    body = []
    for row in component_rows(glyphs):
        r, g, b = row["color"]
        on = row["k"] == highlight
        style = ' style="font-weight:bold;background:#fff3c4"' if on else ""
        body.append(
            f"<tr{style}><td><span style=\"display:inline-block;width:10px;height:10px;"
            f"border-radius:5px;background:rgb({r},{g},{b})\"></span></td>"
            f"<td>{row['k']}</td><td>{row['weight']:.3f}</td>"
            f"<td>{_fmt(row['position'], '.3f')}</td><td>{_fmt(row['rpy'], '.0f')}</td>"
            f"<td>{_fmt(row['sigma_mm'], '.0f')}</td><td>{_fmt(row['sigma_deg'], '.1f')}</td>"
            "</tr>")
    return ('<table class="qgmm-components" style="font-size:11px;border-collapse:collapse;'
            'width:100%">' + head + "".join(body) + "</table>"
            + "<p style='font-size:11px'>1σ: along the widest axis of the position / "
            + html.escape("rotation covariance") + ".</p>")
