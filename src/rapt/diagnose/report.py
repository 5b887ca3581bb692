"""A self-contained HTML diagnosis report (figures embedded, no network needed to view it)."""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Any


def _img(path: Path) -> str:
    if not path.exists():
        return ""
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<figure><img src="data:image/png;base64,{data}" style="max-width:100%"></figure>'


def write_report(evidence: dict[str, Any], diagnosis: dict[str, Any], evidence_dir: str | os.PathLike,
                 out: str | os.PathLike) -> Path:
    """Write the report: ranked causes, detection, saliency summary, heatmap, kinematics."""
    d = Path(evidence_dir)
    esc = html.escape
    det, sal = evidence["detection"], evidence["saliency"]
    rows = "".join(
        f"<tr><td>{k + 1}</td><td>{r['id']}</td><td>{esc(r['name'])}</td>"
        f"<td>{esc(str(r.get('reasoning', '')))}</td></tr>" for k, r in enumerate(diagnosis["ranking"]))
    gates = det["gates"]
    fired = ", ".join(f"{g['name']} ({g['risk']:.1f})" for g in gates["local"]) or "none"
    rng = ", ".join(f"{g['name']} ({g['risk']:.1f})" for g in gates["range"]) or "none"
    tops = "".join(f"<tr><td>{esc(r['name'])}</td><td>{r['group']}</td><td>{r['abs_total']:.2f}</td>"
                   f"<td>{r['onset_before_detection_s']:.2f}</td></tr>" for r in sal["top_dimensions"])
    figs = evidence.get("figures", {})
    notes = "".join(f"<li>{esc(n)}</li>" for n in diagnosis.get("notes", []))
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>rapt diagnosis</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}td,th{{padding:2px 8px;text-align:left}}
table{{border-collapse:collapse}}tr:nth-child(even){{background:#f3f3f3}}</style></head><body>
<h1>Diagnosis: episode {evidence['episode']['index']} of {esc(evidence['episode']['source'])}</h1>
<h2>Ranked causes ({esc(diagnosis['provider'])})</h2>
<table><tr><th>rank</th><th>class</th><th>cause</th><th>reasoning</th></tr>{rows}</table><ul>{notes}</ul>
<h2>Detection</h2><p>step {det['step']} ({det['time_s']:.2f} s), peak risk {det['peak_risk']:.2f},
alarm persistence {det['persistence']:.0%}. Local gate: {fired}. Global gate fired: {gates['global']}.
Range gate: {rng}.</p>
<h2>Saliency</h2><p>IG onset {sal['onset_before_detection_s']:.2f} s before detection; completeness
error {sal['relative_completeness_error']:.2%}; body parts: {esc(json.dumps({k: round(v, 3) for k, v in sal['group_shares'].items()}))}</p>
{_img(d / figs.get('heatmap', 'heatmap.png'))}
<table><tr><th>dimension</th><th>body part</th><th>|attribution|</th><th>onset before detection (s)</th></tr>{tops}</table>
<h2>Kinematics around the detection</h2>{_img(d / figs.get('kinematics', 'kinematics.png'))}
<h2>Robot at the detection</h2>{_img(d / figs['keyframe']) if 'keyframe' in figs else ''}
<p>{esc(str(figs.get('keyframe_note', '')))}</p>
</body></html>"""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    return out
