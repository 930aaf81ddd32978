"""The one-page HTML report of a run or a sweep: one self-contained file.

:func:`run_report` gives the page of a run (its header, summary, check report,
resolved scenario, pictures and a playback of the logged poses on a canvas);
:func:`sweep_report` the page of a sweep (its runs as a sortable table and its
picture).  Both are pure: data in, the page as a string out (``corral report``
reads the folder and writes the file).

The page is safe to open from someone else's run: every string that comes from
a scenario, a summary, a check report or ``runs.csv`` is escaped
(:func:`html.escape`), the playback's data sits in a JSON data block (never
executed) with ``<``, ``>``, ``&`` and U+2028/9 escaped, and a
Content-Security-Policy allows only the page's own inline style and script
(by their SHA-256) and ``data:`` pictures: nothing else runs, nothing is
fetched.

The playback is thinned so that a browser opens it quickly: at most
:data:`MAX_FRAMES` samples, and at most :data:`MAX_VALUES` pose numbers in all
(frames are dropped first; the references are left out where they would cost
frames, the headings above :data:`DOTS_ABOVE` robots); poses are quantised to
1 mm (:func:`quantise`) and stored as little-endian uint16 in base64.
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import html
import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .plotting import COLOURS, MAX_LABELLED, thinned

if TYPE_CHECKING:
    from ..sim.result import Result

#: Most samples the playback gets.
MAX_FRAMES = 400
#: Most pose numbers (robots x frames x values) the playback gets over all its channels.
MAX_VALUES = 10**6
#: Above this many robots their headings are left out (dots only).
DOTS_ABOVE = 10**4
#: The quantisation step of positions (m): 1 mm, larger only where the view spans over 65 m (65535 steps).
STEP = 0.001
#: The value of a missing (non-finite) sample in the uint16 arrays.
MISSING = 65535
#: Longest list, or most rows of a table, shown from a check report or a summary.
MAX_ITEMS = 40
#: Most characters of the resolved scenario shown.
MAX_SCENARIO_CHARS = 400_000
#: Most rows of a sweep's table.
MAX_ROWS = 20_000
#: matplotlib's tab colours of :data:`corral.viz.plotting.COLOURS`, as CSS.
CSS_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
assert len(CSS_COLOURS) == len(COLOURS)


def esc(s: Any) -> str:
    """``str(s)`` escaped for HTML text and attribute values (quotes too)."""
    return html.escape(str(s), quote=True)


def json_block(data: Any) -> str:
    r"""``data`` as JSON safe inside a ``<script type="application/json">`` element.

    ``<``, ``>`` and ``&`` (so no ``</script>`` closes the element) and U+2028/9
    become ``\u`` escapes, which JSON reads back as the same characters.

    Examples
    --------
    >>> json_block({"a": "</script>"})
    '{"a":"\\u003c/script\\u003e"}'
    """
    text = json.dumps(data, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    for ch, rep in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026"), ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        text = text.replace(ch, rep)
    return text


def sha256(text: str) -> str:
    """The CSP source of an inline element's content: ``'sha256-BASE64'``."""
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode("ascii") + "'"


def csp(style: str, script: str) -> str:
    """The Content-Security-Policy of a page whose only style and script are these."""
    return (
        f"default-src 'none'; img-src data:; style-src {sha256(style)}; script-src {sha256(script)}; "
        "base-uri 'none'; form-action 'none'"
    )


# ----------------------------------------------------------------------------- the page's own style and script

STYLE = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#1b1b1b;background:#fafafa}
header{background:#243447;color:#fff;padding:12px 20px}
header h1{margin:0;font-size:20px;word-break:break-word}
header .meta{opacity:.85;font-size:13px;margin-top:4px}
main{padding:8px 20px 40px;max-width:1200px}
section{margin:18px 0}
h2{font-size:17px;border-bottom:1px solid #ccc;padding-bottom:3px}
h3{font-size:15px;margin:14px 0 6px}
table{border-collapse:collapse;margin:4px 0}
td,th{border:1px solid #d4d4d4;padding:2px 7px;text-align:left;vertical-align:top}
th{background:#eef1f4}
td.num{text-align:right;font-variant-numeric:tabular-nums}
pre{background:#f1f1f1;border:1px solid #ddd;padding:8px;overflow:auto;max-height:520px;font-size:12px}
.status{display:inline-block;padding:1px 8px;border-radius:9px;font-weight:600}
.complete,.yes{color:#17663a}.diverged,.interrupted,.no{color:#a4161a}
header .complete{background:#d8f3dc}header .diverged,header .interrupted{background:#ffd6d6}
.warn{background:#fff4ce;border-left:4px solid #e0a800;padding:4px 10px;margin:4px 0;list-style:none}
ul.warnings{padding:0}
.basis{font-size:12px;border:1px solid #888;border-radius:4px;padding:0 4px;margin-right:4px}
.guarantee{margin:8px 0;padding:6px 10px;border:1px solid #ddd;background:#fff}
.guarantee.holds{border-left:4px solid #2e7d32}.guarantee.fails{border-left:4px solid #b0b0b0}
.more{color:#666;font-style:italic}
figure{margin:8px 0;display:inline-block;max-width:100%}
figure img{max-width:100%;border:1px solid #ddd;background:#fff}
figcaption{font-size:12px;color:#555}
#arena{border:1px solid #bbb;background:#fff;display:block;max-width:100%}
.controls{display:flex;gap:10px;align-items:center;margin:6px 0;flex-wrap:wrap}
.controls input[type=range]{flex:1;min-width:200px}
#time{font-variant-numeric:tabular-nums;min-width:170px}
.legend span{margin-right:12px;white-space:nowrap}
.sw{display:inline-block;width:11px;height:11px;border-radius:6px;margin-right:4px;vertical-align:-1px}
.c0{background:#1f77b4}.c1{background:#ff7f0e}.c2{background:#2ca02c}.c3{background:#9467bd}
.c4{background:#8c564b}.c5{background:#e377c2}.c6{background:#bcbd22}.c7{background:#17becf}
.tgt{background:#d62728;border-radius:0}
table.sortable th{cursor:pointer;user-select:none;white-space:nowrap}
table.sortable th[aria-sort=ascending]::after{content:" \\25B2"}
table.sortable th[aria-sort=descending]::after{content:" \\25BC"}
.scroll{overflow:auto;max-height:640px}
"""

SCRIPT = r"""
"use strict";
(function () {
  var COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf"];
  var DARK = ["#0d3c5e", "#8a4100", "#125212", "#4e3470", "#4a2c26", "#8a3c78", "#67670f", "#0a6d78"];

  function sortable(table) {
    var heads = table.tHead.rows[0].cells;
    function key(td) {
      var s = td.textContent.trim();
      return s;
    }
    Array.prototype.forEach.call(heads, function (th, col) {
      th.addEventListener("click", function () {
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
        var vals = rows.map(function (r) { return key(r.cells[col]); });
        var numeric = vals.every(function (v) { return v === "" || isFinite(Number(v)); });
        var order = rows.map(function (r, i) { return i; });
        order.sort(function (a, b) {
          var x = vals[a], y = vals[b];
          if (x === "" || y === "") { return x === y ? a - b : (x === "" ? 1 : -1); }
          var c = numeric ? Number(x) - Number(y) : (x < y ? -1 : (x > y ? 1 : 0));
          return c !== 0 ? dir * c : a - b;
        });
        Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", dir > 0 ? "ascending" : "descending");
        var frag = document.createDocumentFragment();
        order.forEach(function (i) { frag.appendChild(rows[i]); });
        body.appendChild(frag);
      });
    });
  }
  Array.prototype.forEach.call(document.querySelectorAll("table.sortable"), sortable);

  var block = document.getElementById("corral-data");
  var canvas = document.getElementById("arena");
  if (!block || !canvas) { return; }
  var D = JSON.parse(block.textContent);

  function u16(b64) {
    var s = atob(b64), n = s.length >> 1, out = new Uint16Array(n);
    for (var i = 0; i < n; i++) { out[i] = s.charCodeAt(2 * i) | (s.charCodeAt(2 * i + 1) << 8); }
    return out;
  }
  var Q = D.step, X0 = D.origin[0], Y0 = D.origin[1], MISSING = 65535;
  var HQ = 2 * Math.PI / 65536;
  var K = D.t.length, M = D.robots.count;
  var poses = D.robots.poses ? u16(D.robots.poses) : new Uint16Array(0);
  var stride = D.robots.stride;
  var targets = D.targets.xy ? u16(D.targets.xy) : new Uint16Array(0);
  var NT = D.targets.count;
  var refs = D.refs ? u16(D.refs) : null;
  var boxes = D.boxes && D.boxes.poses ? u16(D.boxes.poses) : null;
  var NB = D.boxes ? D.boxes.count : 0;
  var groups = D.robots.group;
  var radius = D.robots.radius;
  var ctx = canvas.getContext("2d");
  var slider = document.getElementById("slider");
  var button = document.getElementById("play");
  var speedSel = document.getElementById("speed");
  var label = document.getElementById("time");
  var view = D.view;  // [xmin, ymin, xmax, ymax]
  var scale = 1, W = 0, H = 0, frame = 0;

  function size() {
    var avail = Math.min(canvas.parentNode.clientWidth || 900, 1100);
    var w = view[2] - view[0], h = view[3] - view[1];
    var maxH = Math.max(240, Math.min(window.innerHeight * 0.75, 900));
    scale = Math.min(avail / w, maxH / h);
    W = Math.max(1, Math.round(w * scale)); H = Math.max(1, Math.round(h * scale));
    var r = window.devicePixelRatio || 1;
    canvas.width = Math.round(W * r); canvas.height = Math.round(H * r);
    canvas.style.width = W + "px"; canvas.style.height = H + "px";
    ctx.setTransform(r, 0, 0, r, 0, 0);
  }
  function px(x) { return (x - view[0]) * scale; }
  function py(y) { return (view[3] - y) * scale; }
  function val(q) { return q * Q; }
  function colour(i) { return COLOURS[groups[i] % COLOURS.length]; }

  function drawStatic() {
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, W, H);
    if (D.world) {
      ctx.strokeStyle = "#666"; ctx.lineWidth = D.world.walls ? 3 : 1;
      ctx.strokeRect(px(0), py(D.world.size[1]), D.world.size[0] * scale, D.world.size[1] * scale);
    }
    D.obstacles.forEach(function (o) {
      ctx.fillStyle = "#bfbfbf"; ctx.strokeStyle = "#4d4d4d"; ctx.lineWidth = 1;
      ctx.beginPath();
      if (o.shape === "circle") {
        ctx.arc(px(o.center[0]), py(o.center[1]), o.radius * scale, 0, 2 * Math.PI);
        ctx.fill(); ctx.stroke();
      } else if (o.shape === "polygon") {
        o.vertices.forEach(function (v, k) {
          if (k) { ctx.lineTo(px(v[0]), py(v[1])); } else { ctx.moveTo(px(v[0]), py(v[1])); }
        });
        ctx.closePath(); ctx.fill(); ctx.stroke();
      } else {
        ctx.lineWidth = 4; ctx.lineCap = "round";
        ctx.moveTo(px(o.points[0][0]), py(o.points[0][1])); ctx.lineTo(px(o.points[1][0]), py(o.points[1][1]));
        ctx.stroke();
      }
    });
    if (D.boxes) {
      D.boxes.goal.forEach(function (g) {
        ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.setLineDash([3, 3]);
        ctx.beginPath(); ctx.arc(px(g[0]), py(g[1]), Math.max(2, D.boxes.tolerance * scale), 0, 2 * Math.PI);
        ctx.stroke();
        ctx.setLineDash([]);
        ctx.beginPath(); ctx.moveTo(px(g[0]) - 4, py(g[1]) - 4); ctx.lineTo(px(g[0]) + 4, py(g[1]) + 4);
        ctx.moveTo(px(g[0]) - 4, py(g[1]) + 4); ctx.lineTo(px(g[0]) + 4, py(g[1]) - 4); ctx.stroke();
      });
    }
  }

  function draw(k) {
    frame = k;
    drawStatic();
    var i, o, x, y;
    if (boxes) {
      for (var b = 0; b < NB; b++) {
        o = (k * NB + b) * 3;
        if (boxes[o] === MISSING) { continue; }
        x = X0 + val(boxes[o]); y = Y0 + val(boxes[o + 1]);
        var th = boxes[o + 2] * HQ - Math.PI, s = D.boxes.size[b];
        ctx.save(); ctx.translate(px(x), py(y)); ctx.rotate(-th);
        ctx.fillStyle = "rgba(205,133,63,0.6)"; ctx.strokeStyle = "#8b4513"; ctx.lineWidth = 1.5;
        ctx.fillRect(-s[0] * scale / 2, -s[1] * scale / 2, s[0] * scale, s[1] * scale);
        ctx.strokeRect(-s[0] * scale / 2, -s[1] * scale / 2, s[0] * scale, s[1] * scale);
        ctx.restore();
      }
    }
    if (D.trails) {
      ctx.lineWidth = 1; ctx.globalAlpha = 0.5;
      for (i = 0; i < M; i++) {
        ctx.strokeStyle = colour(i); ctx.beginPath();
        var started = false;
        for (var j = 0; j <= k; j++) {
          o = (j * M + i) * stride;
          if (poses[o] === MISSING) { started = false; continue; }
          x = px(X0 + val(poses[o])); y = py(Y0 + val(poses[o + 1]));
          if (started) { ctx.lineTo(x, y); } else { ctx.moveTo(x, y); started = true; }
        }
        ctx.stroke();
      }
      ctx.globalAlpha = 1;
    }
    if (refs) {
      ctx.lineWidth = 1;
      for (i = 0; i < M; i++) {
        o = (k * M + i) * 2;
        if (refs[o] === MISSING) { continue; }
        x = px(X0 + val(refs[o])); y = py(Y0 + val(refs[o + 1]));
        ctx.strokeStyle = colour(i); ctx.beginPath();
        ctx.moveTo(x - 3, y); ctx.lineTo(x + 3, y); ctx.moveTo(x, y - 3); ctx.lineTo(x, y + 3); ctx.stroke();
      }
    }
    for (i = 0; i < NT; i++) {
      o = (k * NT + i) * 2;
      if (targets[o] === MISSING) { continue; }
      x = px(X0 + val(targets[o])); y = py(Y0 + val(targets[o + 1]));
      ctx.fillStyle = "#d62728"; ctx.beginPath();
      for (var p = 0; p < 10; p++) {
        var a = Math.PI / 2 + p * Math.PI / 5, rr = (p % 2 ? 3 : 7) * (NT > 24 ? 0.5 : 1);
        var sx = x + rr * Math.cos(a), sy = y - rr * Math.sin(a);
        if (p) { ctx.lineTo(sx, sy); } else { ctx.moveTo(sx, sy); }
      }
      ctx.closePath(); ctx.fill();
    }
    for (i = 0; i < M; i++) {
      o = (k * M + i) * stride;
      if (poses[o] === MISSING) { continue; }
      x = px(X0 + val(poses[o])); y = py(Y0 + val(poses[o + 1]));
      var r = (typeof radius === "number" ? radius : radius[i]) * scale;
      ctx.fillStyle = colour(i);
      if (r < 1.5) { ctx.fillRect(x - 1, y - 1, 2, 2); continue; }
      ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.fill();
      if (stride === 3) {
        var h = poses[o + 2] * HQ - Math.PI;
        ctx.strokeStyle = DARK[groups[i] % DARK.length]; ctx.lineWidth = Math.max(1, r / 4);
        ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + r * Math.cos(h), y - r * Math.sin(h)); ctx.stroke();
      }
    }
    if (D.labels) {
      ctx.fillStyle = "#222"; ctx.font = "11px sans-serif";
      for (i = 0; i < M; i++) {
        o = (k * M + i) * stride;
        if (poses[o] === MISSING) { continue; }
        ctx.fillText(D.labels[i], px(X0 + val(poses[o])) + 6, py(Y0 + val(poses[o + 1])) - 6);
      }
    }
    slider.value = String(k);
    label.textContent = "t = " + D.t[k].toFixed(2) + " s / " + D.t[K - 1].toFixed(2) + " s (sample " +
      (k + 1) + " of " + K + ")";
    canvas.setAttribute("data-frame", String(k));
  }

  var playing = false, simTime = 0, last = null;
  function frameAt(t) {
    var lo = 0, hi = K - 1;
    while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (D.t[mid] <= t) { lo = mid; } else { hi = mid - 1; } }
    return lo;
  }
  function tick(now) {
    if (!playing) { return; }
    if (last !== null) { simTime += (now - last) / 1000 * Number(speedSel.value); }
    last = now;
    var k = frameAt(simTime);
    if (k !== frame) { draw(k); }
    if (k >= K - 1) { setPlaying(false); return; }
    window.requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    playing = on && K > 1;
    button.textContent = playing ? "Pause" : "Play";
    if (playing) {
      if (frame >= K - 1) { frame = 0; draw(0); }
      simTime = D.t[frame]; last = null; window.requestAnimationFrame(tick);
    }
  }
  slider.max = String(K - 1);
  slider.disabled = K < 2;
  slider.addEventListener("input", function () { draw(Number(slider.value)); simTime = D.t[frame]; last = null; });
  button.addEventListener("click", function () { setPlaying(!playing); });
  button.disabled = K < 2;
  window.addEventListener("resize", function () { size(); draw(frame); });
  window.corralPlayback = {
    frame: function () { return frame; },
    frames: K,
    toPixel: function (x, y) { return [px(x), py(y)]; }
  };
  size();
  draw(0);
})();
"""


# ----------------------------------------------------------------------------- values as HTML


def _fmt(v: Any) -> str:
    """A scalar as text: numbers to 6 significant digits, None as a dash."""
    if v is None:
        return "\u2014"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return str(v)


def _scalar(v: Any) -> str:
    return esc(_fmt(v))


def _verdict(v: bool) -> str:
    """Whether something holds, coloured."""
    return f'<span class="{"yes" if v else "no"}">{_fmt(v)}</span>'


def _is_scalar(v: Any) -> bool:
    return v is None or isinstance(v, str | int | float | bool)


def _more(n: int) -> str:
    return f'<span class="more">\u2026 and {n} more</span>' if n > 0 else ""


def value_html(v: Any, depth: int = 0) -> str:
    """Any JSON-like value as escaped HTML: mappings as tables, lists of scalars as text, matrices as tables.

    Long lists and tables show their first :data:`MAX_ITEMS` entries and count the rest.

    Parameters
    ----------
    v : object
        A JSON-like value (a check report, a summary, a part of one).
    depth : int
        How deep it is nested (beyond 6 levels a value is shown as JSON text).

    Returns
    -------
    str
        The HTML; every string in ``v`` is escaped.
    """
    if _is_scalar(v):
        return _scalar(v)
    if depth > 6:
        return esc(json.dumps(v, default=str)[:2000])
    if isinstance(v, Mapping):
        if not v:
            return '<span class="more">(none)</span>'
        items = list(v.items())
        rows = "".join(f"<tr><th>{esc(k)}</th><td>{value_html(x, depth + 1)}</td></tr>" for k, x in items[:MAX_ITEMS])
        extra = f"<tr><td colspan=2>{_more(len(items) - MAX_ITEMS)}</td></tr>" if len(items) > MAX_ITEMS else ""
        return f"<table>{rows}{extra}</table>"
    if isinstance(v, list | tuple):
        if not v:
            return '<span class="more">(none)</span>'
        if all(_is_scalar(x) for x in v):
            shown = ", ".join(_scalar(x) for x in v[:MAX_ITEMS])
            return shown + (" " + _more(len(v) - MAX_ITEMS) if len(v) > MAX_ITEMS else "")
        if all(isinstance(r, list | tuple) and all(_is_scalar(x) for x in r) for r in v):  # a matrix
            rows = "".join(
                "<tr>"
                + "".join(f'<td class="num">{_scalar(x)}</td>' for x in r[:MAX_ITEMS])
                + (f"<td>{_more(len(r) - MAX_ITEMS)}</td>" if len(r) > MAX_ITEMS else "")
                + "</tr>"
                for r in v[:MAX_ITEMS]
            )
            extra = f"<tr><td colspan=3>{_more(len(v) - MAX_ITEMS)}</td></tr>" if len(v) > MAX_ITEMS else ""
            return f"<table>{rows}{extra}</table>"
        parts = "".join(f"<li>{value_html(x, depth + 1)}</li>" for x in v[:MAX_ITEMS])
        return f"<ol>{parts}</ol>" + _more(len(v) - MAX_ITEMS)
    return esc(str(v))


def _warnings_html(warnings: Sequence[Any]) -> str:
    if not warnings:
        return '<p class="more">No warnings.</p>'
    items = "".join(f'<li class="warn">{esc(w)}</li>' for w in warnings[:MAX_ITEMS])
    return f'<ul class="warnings">{items}</ul>' + _more(len(warnings) - MAX_ITEMS)


#: The check report's keys shown in a section of their own (the rest go under "every other field").
_ASSUMPTION_KEYS = ("ok", "assumptions", "violations", "partially_informed", "refusal", "design_refusal")
_GAIN_KEYS = ("law", "c", "mu", "kappa", "sigma", "beta", "P", "K", "phi", "are_residual", "signed_weights")
_BOUND_KEYS = ("theorem2_bound", "mu_exceeds_sigma", "sampled_data", "references", "avoidance", "transport")
_GUARANTEE_KEYS = ("guarantee", "guarantees")


def _assumptions_html(rep: Mapping[str, Any]) -> str:
    from ..report import ASSUMPTION_TITLES, PAPER_ASSUMPTION1

    titles = dict(ASSUMPTION_TITLES) | {"1_paper": PAPER_ASSUMPTION1}
    rows = []
    for k, holds in (rep.get("assumptions") or {}).items():
        why = (rep.get("violations") or {}).get(k) or []
        rows.append(
            f"<tr><th>Assumption {esc(k)}</th><td>{esc(titles.get(k, ''))}</td><td>{_verdict(bool(holds))}</td>"
            f"<td>{value_html(why) if why else ''}</td></tr>"
        )
    table = (
        "<table><tr><th></th><th>what</th><th>holds</th><th>violations</th></tr>" + "".join(rows) + "</table>"
        if rows
        else ""
    )
    verdict = f"<p>All checks hold: {_verdict(bool(rep.get('ok')))}</p>" if "ok" in rep else ""
    rest = {k: rep[k] for k in ("partially_informed", "refusal", "design_refusal") if k in rep}
    return verdict + table + value_html(rest)


def _guarantees_html(rep: Mapping[str, Any]) -> str:
    out = []
    if rep.get("guarantee"):
        out.append(f"<p><strong>The guarantee for this run:</strong> {esc(rep['guarantee'])}</p>")
    for g in rep.get("guarantees") or []:
        if not isinstance(g, Mapping):
            out.append(f"<div class='guarantee'>{value_html(g)}</div>")
            continue
        holds = bool(g.get("holds"))
        conds = "".join(
            f"<li>{_verdict(bool(c.get('holds')))} {esc(c.get('text', ''))}</li>"
            if isinstance(c, Mapping)
            else f"<li>{value_html(c)}</li>"
            for c in g.get("conditions") or []
        )
        others = {k: v for k, v in g.items() if k not in ("statement", "basis", "reference", "conditions", "holds")}
        out.append(
            f'<div class="guarantee {"holds" if holds else "fails"}">'
            f'<span class="basis">{esc(g.get("basis", ""))}</span>'
            f"<strong>{'holds' if holds else 'does not hold'}</strong>: {esc(g.get('statement', ''))}"
            f"<ul>{conds}</ul><div class='more'>basis: {esc(g.get('basis', ''))}; "
            f"reference: {esc(g.get('reference', ''))}</div>{value_html(others) if others else ''}</div>"
        )
    return "".join(out) or '<p class="more">No guarantees.</p>'


def check_html(rep: Mapping[str, Any] | None, text: str | None = None, error: str | None = None) -> str:
    """The check report as HTML sections: warnings, assumptions, gains, bounds, guarantees, the rest.

    Parameters
    ----------
    rep : mapping or None
        :func:`corral.report.check_report`'s dict (``corral check --json``).
    text : str, optional
        :func:`corral.report.format_report`'s text (what ``corral check`` prints).
    error : str, optional
        Why there is no report (the scenario could not be assembled).

    Returns
    -------
    str
        The HTML, every string escaped.
    """
    if rep is None:
        return f'<p class="warn">No check report: {esc(error or "not computed")}</p>'
    shown = set(_ASSUMPTION_KEYS + _GAIN_KEYS + _BOUND_KEYS + _GUARANTEE_KEYS + ("warnings",))
    gains = {k: rep[k] for k in _GAIN_KEYS if k in rep}
    bounds = {k: rep[k] for k in _BOUND_KEYS if k in rep}
    rest = {k: v for k, v in rep.items() if k not in shown}
    parts = [
        '<h3 id="check-warnings">Warnings</h3>',
        _warnings_html(rep.get("warnings") or []),
        '<h3 id="check-assumptions">Assumptions</h3>',
        _assumptions_html(rep),
        '<h3 id="check-gains">Gains</h3>',
        value_html(gains),
        '<h3 id="check-bounds">Bounds</h3>',
        value_html(bounds),
        '<h3 id="check-guarantees">Guarantees</h3>',
        _guarantees_html(rep),
        '<h3 id="check-rest">Every other field</h3>',
        value_html(rest),
    ]
    if text is not None:
        parts += ["<details><summary>What <code>corral check</code> prints</summary>", f"<pre>{esc(text)}</pre>"]
        parts.append("</details>")
    return "".join(parts)


def pictures_html(pictures: Mapping[str, bytes]) -> str:
    """The pictures (PNG bytes by file name) inline as ``data:`` URIs, each with its name."""
    out = []
    for name, data in pictures.items():
        uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
        out.append(f'<figure><img src="{uri}" alt="{esc(name)}"><figcaption>{esc(name)}</figcaption></figure>')
    return "".join(out) or '<p class="more">No pictures.</p>'


# ----------------------------------------------------------------------------- the playback's data


def quantise(values: Any, origin: float, step: float) -> Any:
    """Coordinates as uint16 steps from ``origin`` (:data:`MISSING` for a non-finite one).

    Parameters
    ----------
    values : ndarray
        Coordinates (m).
    origin, step : float
        The value of step 0 and the size of a step (m).

    Returns
    -------
    ndarray of uint16
        ``round((values - origin) / step)``, clipped to 0..65534.

    Examples
    --------
    >>> quantise(np.array([0.0, 0.0014, np.nan]), 0.0, 0.001).tolist()
    [0, 1, 65535]
    """
    v = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        q = np.clip(np.round((v - origin) / step), 0, MISSING - 1)
    q = np.where(np.isfinite(v), q, MISSING)
    return q.astype("<u2")


def _angles(th: Any) -> Any:
    th = np.asarray(th, dtype=float)
    with np.errstate(invalid="ignore"):
        q = np.round(np.mod(th + np.pi, 2 * np.pi) / (2 * np.pi / 65536)) % 65536
    return np.where(np.isfinite(th), np.minimum(q, MISSING - 1), MISSING).astype("<u2")


def _b64(a: Any) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<u2").tobytes()).decode("ascii")


def playback_data(res: Result) -> dict[str, Any]:
    """The playback's data of a run: thinned samples, quantised poses, the arena.

    Parameters
    ----------
    res : Result
        The run (a fresh one or :func:`corral.runs.load`'s).

    Returns
    -------
    dict
        JSON-ready: ``t`` (the kept times), ``index`` (their sample numbers),
        ``step`` and ``origin`` (the quantisation), ``view`` (``[xmin, ymin,
        xmax, ymax]``), ``world``, ``obstacles``, ``robots`` (``count``,
        ``stride`` 3 with headings or 2, ``group``, ``groups``, ``radius``,
        ``poses`` base64 uint16 frame-major), ``targets``, ``refs`` (or None),
        ``boxes`` (or None), ``labels`` (or None), ``trails`` and
        ``values``/``unthinned_values`` (how many pose numbers were kept of all).
    """
    sc = res.scenario
    M, T = res.M, len(res.t)
    NT = len(res.targets)
    if res.pose is not None:
        robot_xy, heading = res.pose[:, :, :2], res.pose[:, :, 2]
    else:
        robot_xy, heading = res.x_F[:, :, [0, 2]], None
    stride = 3 if heading is not None and M <= DOTS_ABOVE else 2
    target_xy = res.x_E[:, :, [0, 2]]
    boxes = res.arrays.get("boxes")
    NB = 0 if boxes is None or not len(sc.boxes) else len(sc.boxes)
    ref = res.arrays.get("ref")
    per_frame = M * stride + NT * 2 + NB * 3
    want = min(T, MAX_FRAMES)
    with_refs = ref is not None and min(want, MAX_VALUES // max(1, per_frame + 2 * M)) >= want
    if with_refs:
        per_frame += 2 * M
    frames = max(1, min(want, MAX_VALUES // max(1, per_frame)))
    keep = thinned(T, frames)
    # the view: everything drawn, over the kept frames
    xs: list[Any] = [robot_xy[keep, :, 0].ravel(), target_xy[keep, :, 0].ravel()]
    ys: list[Any] = [robot_xy[keep, :, 1].ravel(), target_xy[keep, :, 1].ravel()]
    if sc.world is not None:
        xs.append(np.array([0.0, sc.world.size[0]]))
        ys.append(np.array([0.0, sc.world.size[1]]))
    obstacles = []
    for o in sc.obstacles:
        if o.shape == "circle":
            obstacles.append({"shape": "circle", "center": list(o.center), "radius": o.radius})
            xs.append(np.array([o.center[0] - o.radius, o.center[0] + o.radius]))
            ys.append(np.array([o.center[1] - o.radius, o.center[1] + o.radius]))
        else:
            pts = np.array(o.vertices if o.shape == "polygon" else o.points, dtype=float)
            obstacles.append({"shape": o.shape, "vertices" if o.shape == "polygon" else "points": pts.tolist()})
            xs.append(pts[:, 0])
            ys.append(pts[:, 1])
    if NB:
        assert boxes is not None
        xs += [boxes[keep, :, 0].ravel(), np.array([b.goal[0] for b in sc.boxes])]
        ys += [boxes[keep, :, 1].ravel(), np.array([b.goal[1] for b in sc.boxes])]
    ax, ay = np.concatenate(xs), np.concatenate(ys)
    ax, ay = ax[np.isfinite(ax)], ay[np.isfinite(ay)]
    if not ax.size:
        ax = ay = np.array([0.0])
    rmax = max([f.robot.radius for f in sc.followers] + [0.0])
    x0, x1, y0, y1 = float(ax.min()), float(ax.max()), float(ay.min()), float(ay.max())
    pad = max(0.05 * max(x1 - x0, y1 - y0), 2 * rmax, 0.1)
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    step = max(STEP, (x1 - x0) / (MISSING - 1), (y1 - y0) / (MISSING - 1))
    origin = [round(x0, 3), round(y0, 3)]

    def xy(a: Any) -> Any:
        return np.stack([quantise(a[..., 0], origin[0], step), quantise(a[..., 1], origin[1], step)], axis=-1)

    robots = xy(robot_xy[keep])
    if stride == 3:
        assert heading is not None
        robots = np.concatenate([robots, _angles(heading[keep])[..., None]], axis=-1)
    radii = [f.robot.radius for f in sc.followers]
    group_of = {g: i for i, g in enumerate(res.subgroups)}
    data: dict[str, Any] = {
        "t": [round(float(t), 4) for t in res.t[keep]],
        "index": [int(k) for k in keep],
        "step": step,
        "origin": origin,
        "view": [x0, y0, x1, y1],
        "world": None if sc.world is None else {"size": list(sc.world.size), "walls": bool(sc.world.walls)},
        "obstacles": obstacles,
        "robots": {
            "count": M,
            "stride": stride,
            "group": [group_of.get(g, 0) for g in res.follower_groups],
            "groups": list(res.subgroups),
            "radius": radii[0] if len(set(radii)) <= 1 and radii else radii,
            "poses": _b64(robots),
        },
        "targets": {"count": NT, "ids": list(res.targets), "xy": _b64(xy(target_xy[keep]))},
        "refs": _b64(xy(ref[keep][:, :, [0, 2]])) if with_refs and ref is not None else None,
        "boxes": None,
        "labels": list(res.followers) if M <= MAX_LABELLED else None,
        "trails": M <= MAX_LABELLED,
        "values": int(len(keep) * per_frame),
        "unthinned_values": int(T * (M * (3 if heading is not None else 2) + NT * 2 + NB * 3 + 2 * M)),
    }
    if NB:
        assert boxes is not None
        b = np.concatenate([xy(boxes[keep, :, :2]), _angles(boxes[keep, :, 2])[..., None]], axis=-1)
        data["boxes"] = {
            "count": NB,
            "ids": [bx.id for bx in sc.boxes],
            "size": [list(bx.size) for bx in sc.boxes],
            "goal": [list(bx.goal) for bx in sc.boxes],
            "tolerance": sc.transport.deliver_tolerance,
            "poses": _b64(b),
        }
    return data


# ----------------------------------------------------------------------------- the pages


def _page(title: str, body: str, data: Any = None) -> str:
    data_block = (
        f'<script type="application/json" id="corral-data">{json_block(data)}</script>' if data is not None else ""
    )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">\n'
        f'<meta http-equiv="Content-Security-Policy" content="{esc(csp(STYLE, SCRIPT))}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{esc(title)}</title>\n"
        f"<style>{STYLE}</style>\n"
        f"</head><body>\n{body}\n{data_block}\n<script>{SCRIPT}</script>\n</body></html>\n"
    )


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")


def _header(title: str, status: str | None, extra: str, date: str | None) -> str:
    from .. import __version__

    badge = f' <span class="status {esc(status)}">{esc(status)}</span>' if status else ""
    return (
        f"<header><h1>{esc(title)}{badge}</h1><div class='meta'>{extra}corral {esc(__version__)}; "
        f"report written {esc(date or _now())}</div></header>"
    )


def _legend(groups: Sequence[str]) -> str:
    spans = [f'<span><i class="sw c{i % len(CSS_COLOURS)}"></i>subgroup {esc(g)}</span>' for i, g in enumerate(groups)]
    shown = spans[: len(CSS_COLOURS)]
    more = (
        f"<span class='more'>(colours repeat over {len(groups)} subgroups)</span>" if len(groups) > len(shown) else ""
    )
    return f'<div class="legend">{"".join(shown)}{more}<span><i class="sw tgt"></i>target</span></div>'


def run_report(
    result: Result,
    *,
    check: Mapping[str, Any] | None,
    scenario_text: str,
    pictures: Mapping[str, bytes],
    summary: Mapping[str, Any],
    check_text: str | None = None,
    check_error: str | None = None,
    date: str | None = None,
    saved: str | None = None,
) -> str:
    """The one-page report of a run.

    Parameters
    ----------
    result : Result
        The run (:func:`corral.runs.load`'s): the playback is drawn from it.
    check : mapping or None
        Its scenario's check report (:func:`corral.report.check_report`,
        what ``corral check --json`` prints); None with ``check_error``.
    scenario_text : str
        The resolved scenario (``scenario.toml``), shown as text.
    pictures : mapping of str to bytes
        PNG files by name (``trajectories.png``, ``error.png``, ...), inlined.
    summary : mapping
        ``summary.json``.
    check_text : str, optional
        What ``corral check`` prints (:func:`corral.report.format_report`).
    check_error : str, optional
        Why there is no check report.
    date : str, optional
        When the report was written (default: now, UTC).
    saved : str, optional
        When the run was saved (shown in the header).

    Returns
    -------
    str
        The HTML page: self-contained, every string from the run escaped, no
        script but its own (its Content-Security-Policy).

    Examples
    --------
    >>> from corral import assemble, load, simulate
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> page = run_report(res, check=None, scenario_text="", pictures={}, summary=res.summary())
    >>> page.startswith("<!DOCTYPE html>"), "Content-Security-Policy" in page
    (True, True)
    """
    sc = result.scenario
    status = str(summary.get("status", result.status))
    data = playback_data(result)
    scen = scenario_text
    cut = ""
    if len(scen) > MAX_SCENARIO_CHARS:
        cut = (
            f'<p class="more">The first {MAX_SCENARIO_CHARS} characters of {len(scen)}; '
            "the whole file is the folder's scenario.toml.</p>"
        )
        scen = scen[:MAX_SCENARIO_CHARS]
    thinned_note = (
        f"{len(data['t'])} of {len(result.t)} samples, {result.M} robots"
        + ("" if data["robots"]["stride"] == 3 or result.pose is None else ", positions only")
        + ("" if data["refs"] is not None else ", references not drawn")
        + "; poses to 1 mm"
    )
    speeds = (0.1, 0.25, 0.5, 1, 2, 5, 10, 20, 50, 100)
    duration = float(result.t[-1]) if len(result.t) else 0.0
    default = next((s for s in speeds if s >= 1 and duration / s <= 20.0), speeds[-1])  # real time, or 20 s
    options = "".join(f'<option value="{s}"{" selected" if s == default else ""}>{s:g}\u00d7</option>' for s in speeds)
    extra = (
        f"{esc(sc.description)}<br>" if sc.description else ""
    ) + f"{esc(result.dynamics)}, {esc(result.law)} law, {result.M} followers, {len(result.targets)} targets; "
    if saved:
        extra += f"run saved {esc(saved)}; "
    body = (
        _header(f"{sc.name}", status, extra, date)
        + "<main>"
        + (
            f'<section id="status-error"><p class="warn">{esc(summary.get("error"))}</p></section>'
            if summary.get("error")
            else ""
        )
        + '<section id="playback"><h2>Playback</h2>'
        '<div class="controls"><button id="play" type="button">Play</button>'
        '<input id="slider" type="range" min="0" max="0" value="0" step="1" aria-label="time">'
        f'<label>speed <select id="speed">{options}</select></label><span id="time"></span></div>'
        '<canvas id="arena" width="800" height="500"></canvas>'
        f"{_legend(result.subgroups)}<p class='more'>{esc(thinned_note)}</p></section>"
        '<section id="summary"><h2>Summary</h2>'
        + _warnings_html(list(summary.get("warnings") or []))
        + value_html(dict(summary))
        + "</section>"
        '<section id="check"><h2>Check report</h2>' + check_html(check, check_text, check_error) + "</section>"
        '<section id="pictures"><h2>Pictures</h2>' + pictures_html(pictures) + "</section>"
        '<section id="scenario"><h2>Resolved scenario</h2>' + cut + f"<pre>{esc(scen)}</pre></section>"
        "</main>"
    )
    return _page(f"corral report: {sc.name}", body, data)


def sweep_keys(columns: Sequence[str]) -> list[str]:
    """The swept keys of ``runs.csv``'s columns: those between ``seed`` and ``status``.

    Examples
    --------
    >>> sweep_keys(["run", "seed", "controller.mu", "status", "final_error"])
    ['controller.mu']
    """
    cols = list(columns)
    try:
        start = cols.index("seed") + 1
    except ValueError:
        return []
    end = cols.index("status") if "status" in cols[start:] else start
    return cols[start:end]


def _numeric(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def sweep_report(
    rows: Sequence[Mapping[str, str]],
    *,
    columns: Sequence[str],
    pictures: Mapping[str, bytes],
    name: str | None = None,
    date: str | None = None,
) -> str:
    """The one-page report of a sweep: its runs as a sortable table, and its picture.

    Parameters
    ----------
    rows : sequence of mapping
        ``runs.csv``'s rows (column name to the cell's text, as :class:`csv.DictReader` reads them).
    columns : sequence of str
        Its columns, in order.
    pictures : mapping of str to bytes
        PNG files by name (``sweep.png``).
    name : str, optional
        The sweep's name (default: the ``scenario`` column's first value).
    date : str, optional
        When the report was written (default: now, UTC).

    Returns
    -------
    str
        The HTML page (self-contained, every cell escaped; a click on a header
        sorts the table by that column, numbers as numbers, empty cells last).

    Examples
    --------
    >>> page = sweep_report([{"run": "0", "seed": "0", "status": "complete"}],
    ...                     columns=["run", "seed", "status"], pictures={})
    >>> 'class="sortable"' in page
    True
    """
    keys = sweep_keys(columns)
    title = name or (rows[0].get("scenario") if rows and rows[0].get("scenario") else "sweep")
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r.get("status") or "?"] = statuses.get(r.get("status") or "?", 0) + 1
    seeds = len({r.get("seed") for r in rows})
    info = {
        "runs": len(rows),
        "swept keys": ", ".join(keys) or "(none: seeds only)",
        "seeds": seeds,
        "grid points": len({tuple(r.get(k) for k in keys) for r in rows}),
    } | {f"status {k}": v for k, v in statuses.items()}
    shown = rows[:MAX_ROWS]
    numeric = {c: all((r.get(c) or "") == "" or _numeric(r.get(c) or "") for r in shown) for c in columns}
    head = "".join(f'<th scope="col">{esc(c)}</th>' for c in columns)
    body_rows = "".join(
        "<tr>"
        + "".join(
            f'<td class="num">{esc(r.get(c) or "")}</td>' if numeric[c] else f"<td>{esc(r.get(c) or '')}</td>"
            for c in columns
        )
        + "</tr>"
        for r in shown
    )
    cut = (
        f'<p class="more">The first {MAX_ROWS} runs of {len(rows)} (runs.csv has them all).</p>'
        if len(rows) > MAX_ROWS
        else ""
    )
    body = (
        _header(f"{title}: sweep of {len(rows)} runs", None, "", date)
        + "<main>"
        + f'<section id="plan"><h2>The sweep</h2>{value_html(info)}</section>'
        + '<section id="pictures"><h2>Pictures</h2>'
        + pictures_html(pictures)
        + "</section>"
        + '<section id="runs"><h2>Runs</h2><p class="more">Click a column\'s header to sort by it.</p>'
        + cut
        + f'<div class="scroll"><table class="sortable" id="runs-table"><thead><tr>{head}</tr></thead>'
        + f"<tbody>{body_rows}</tbody></table></div></section>"
        + "</main>"
    )
    return _page(f"corral report: {title} sweep", body)
