"""The bridge's page (``arraycal watch --serve``): a read-only local web server over a watch's
output directory, on the standard library's ``http.server``.

``GET /`` is one self-contained page (its script and style inline, no external file: it works
offline on a boat) that fetches ``live.json`` every half second and redraws when it changed:
the map (sensors coloured by status with their error ellipses, the lines sailed, the boat, the
next line with its bearing and distance from the boat), the sensors still short of the target,
and the log of updates. ``GET /live.json`` is the file as the watch last wrote it. Nothing else
is served, and no method but GET and HEAD is answered (405): there is no way to write.
"""

import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

DEFAULT_HOST = "127.0.0.1"
REFRESH_MS = 500  # how often the page fetches live.json


class Server:
    """A running page server: ``url``, and ``close()`` to stop it."""

    def __init__(self, httpd, thread):
        self._httpd, self._thread = httpd, thread
        host, port = httpd.server_address[:2]
        self.host, self.port = host, port
        self.url = f"http://{host}:{port}/"

    def close(self):
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)


def parse_address(text):
    """``[HOST:]PORT`` as (host, port); the host defaults to 127.0.0.1 (this machine only).
    ValueError on a bad port."""
    host, _, port = str(text).rpartition(":")
    port = int(port)
    if not 0 <= port <= 65535:
        raise ValueError(f"port {port} is out of range (0-65535)")
    return (host.strip("[]") or DEFAULT_HOST), port


def serve_directory(directory, host=DEFAULT_HOST, port=0):
    """Serve the page and ``directory/live.json`` on ``host:port`` (port 0: any free one) from
    a daemon thread. Returns a ``Server``."""
    directory = Path(directory)

    class Handler(_Handler):
        live = directory / "live.json"

    httpd = ThreadingHTTPServer((host, port), Handler)
    httpd.daemon_threads = True
    thread = threading.Thread(target=httpd.serve_forever, name="arraycal-page", daemon=True)
    thread.start()
    return Server(httpd, thread)


class _Handler(BaseHTTPRequestHandler):
    live = None  # the live.json path, set per server
    server_version = "arraycal"

    def log_message(self, format, *args):  # noqa: A002  (the library does not print)
        pass

    def _send(self, status, body, kind, head=False):
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def do_GET(self, head=False):  # noqa: N802  (http.server's name)
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, PAGE.encode(), "text/html; charset=utf-8", head)
        elif path == "/live.json":
            try:
                body = self.live.read_bytes()
            except FileNotFoundError:
                self._send(HTTPStatus.NOT_FOUND, b"{}", "application/json", head)
                return
            self._send(HTTPStatus.OK, body, "application/json", head)
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain", head)

    def do_HEAD(self):  # noqa: N802
        self.do_GET(head=True)

    def _refuse(self):
        self._send(HTTPStatus.METHOD_NOT_ALLOWED, b"read-only\n", "text/plain")

    do_POST = do_PUT = do_DELETE = do_PATCH = _refuse  # noqa: N815


PAGE = (
    """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>arraycal watch</title>
<style>
body { font: 14px/1.35 system-ui, sans-serif; margin: 0; background: #f4f5f7; color: #111; }
header { padding: 8px 14px; background: #16324f; color: #fff; }
header b { font-size: 17px; }
main { display: grid; grid-template-columns: minmax(420px, 3fr) minmax(300px, 2fr); gap: 10px;
  padding: 10px; }
section { background: #fff; border-radius: 6px; padding: 8px 10px; }
#map { width: 100%; height: 70vh; background: #eaf2f8; }
#next { font-size: 16px; padding: 6px 8px; background: #e8f0fe; border-left: 5px solid #1a56db; }
#next.done { background: #e6f4ea; border-color: #188038; }
table { border-collapse: collapse; width: 100%; }
th, td { text-align: left; padding: 2px 6px; border-bottom: 1px solid #ddd; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
#log { max-height: 32vh; overflow-y: auto; font-size: 12px; }
#log div { border-bottom: 1px solid #eee; padding: 2px 0; }
.legend span { display: inline-block; margin-right: 10px; }
.dot { display: inline-block; width: 10px; height: 10px; border-radius: 5px; }
</style></head>
<body>
<header><b>arraycal watch</b> <span id="state">waiting for live.json</span></header>
<main>
<section>
<div id="next">no update yet</div>
<svg id="map" xmlns="http://www.w3.org/2000/svg"></svg>
<div class="legend" id="legend"></div>
</section>
<section>
<h3>Sensors short of the target <span id="nshort"></span></h3>
<table id="short"><thead><tr><th>sensor</th><th>status</th><th>sigma m</th>
<th>sigma deg</th><th>note</th></tr></thead><tbody></tbody></table>
<h3>Log</h3>
<div id="log"></div>
</section>
</main>
<script>
"use strict";
const REFRESH_MS = """
    + str(REFRESH_MS)
    + """;
const MAGNIFY = 100;  // ellipses: 2-sigma, magnified this many times
const COLOURS = {ok: "#188038", weak: "#e37400", pending: "#9aa0a6", unobservable: "#c5221f",
  failed: "#c5221f", misfit: "#a142f4", moved: "#1a73e8"};
const SVG = "http://www.w3.org/2000/svg";
let shown = null;

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVG, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}
function text(node, s) { node.textContent = s; return node; }
function fmt(v, d) { return v === null || v === undefined ? "-" : Number(v).toFixed(d); }
function colour(s) {
  if (s.status === "ok" && !s.meets_target) return COLOURS.weak;
  return COLOURS[s.status] || "#5f6368";
}

function drawMap(doc) {
  const svg = document.getElementById("map");
  while (svg.firstChild) svg.removeChild(svg.firstChild);
  const pts = [];
  doc.sensors.forEach(s => pts.push([s.x_m, s.y_m]));
  doc.lines.forEach(l => { pts.push(l.start_m); pts.push(l.end_m); });
  if (doc.next_line) { pts.push(doc.next_line.start_m); pts.push(doc.next_line.end_m); }
  if (doc.boat) pts.push([doc.boat.x_m, doc.boat.y_m]);
  let x0 = Math.min(...pts.map(p => p[0])), x1 = Math.max(...pts.map(p => p[0]));
  let y0 = Math.min(...pts.map(p => p[1])), y1 = Math.max(...pts.map(p => p[1]));
  const pad = 0.08 * Math.max(x1 - x0, y1 - y0, 10);
  x0 -= pad; x1 += pad; y0 -= pad; y1 += pad;
  svg.setAttribute("viewBox", `${x0} ${-y1} ${x1 - x0} ${y1 - y0}`);
  const u = Math.max(x1 - x0, y1 - y0) / 400;  // one screen pixel, roughly
  const g = el("g", {transform: "scale(1,-1)"}, svg);  // north up: y flipped
  doc.lines.forEach(l => {
    el("line", {x1: l.start_m[0], y1: l.start_m[1], x2: l.end_m[0], y2: l.end_m[1],
      stroke: "#5f6368", "stroke-width": 2 * u, "stroke-opacity": 0.7, class: "sailed"}, g);
  });
  doc.sensors.forEach(s => {
    const e = s.ellipse;
    if (e) {
      const rot = 90 - e.azimuth_deg;  // from east, counter-clockwise
      el("ellipse", {cx: s.x_m, cy: s.y_m, rx: Math.max(2 * MAGNIFY * e.semi_major_m, u),
        ry: Math.max(2 * MAGNIFY * e.semi_minor_m, u), fill: "none", stroke: colour(s),
        "stroke-width": u, transform: `rotate(${rot} ${s.x_m} ${s.y_m})`}, g);
    }
    const c = el("circle", {cx: s.x_m, cy: s.y_m, r: 4 * u, fill: colour(s),
      class: "sensor", "data-id": s.sensor_id}, g);
    text(el("title", {}, c), `${s.sensor_id} ${s.status}`);
    const t = el("text", {x: s.x_m + 5 * u, y: -s.y_m - 5 * u, "font-size": 11 * u,
      fill: "#333", transform: "scale(1,-1)"}, g);
    text(t, s.sensor_id);
  });
  const n = doc.next_line;
  if (n) {
    const m = el("marker", {id: "arrow", viewBox: "0 0 10 10", refX: 5, refY: 5,
      markerWidth: 3, markerHeight: 3, orient: "auto"}, el("defs", {}, svg));
    el("path", {d: "M 0 0 L 10 5 L 0 10 z", fill: "#1a56db"}, m);
    el("line", {x1: n.start_m[0], y1: n.start_m[1], x2: n.end_m[0], y2: n.end_m[1],
      stroke: "#1a56db", "stroke-width": 5 * u, id: "next-line", "marker-end": "url(#arrow)"},
      g);
    el("circle", {cx: n.start_m[0], cy: n.start_m[1], r: 6 * u, fill: "#1a56db"}, g);
    if (doc.boat) {
      el("line", {x1: doc.boat.x_m, y1: doc.boat.y_m, x2: n.start_m[0], y2: n.start_m[1],
        stroke: "#1a56db", "stroke-width": 1.5 * u, "stroke-dasharray": `${6 * u} ${4 * u}`}, g);
    }
  }
  if (doc.boat) {
    const b = doc.boat, h = b.heading_deg * Math.PI / 180, r = 9 * u;
    const tip = [b.x_m + r * Math.sin(h), b.y_m + r * Math.cos(h)];
    const l = [b.x_m + 0.6 * r * Math.sin(h + 2.5), b.y_m + 0.6 * r * Math.cos(h + 2.5)];
    const rr = [b.x_m + 0.6 * r * Math.sin(h - 2.5), b.y_m + 0.6 * r * Math.cos(h - 2.5)];
    el("polygon", {points: [tip, l, rr].map(p => p.join(",")).join(" "), fill: "#111",
      id: "boat"}, g);
  }
  const leg = document.getElementById("legend");
  leg.innerHTML = "";
  [["ok, inside the target", COLOURS.ok], ["short of the target", COLOURS.weak],
   ["not solved yet", COLOURS.pending], ["unobservable / failed", COLOURS.failed],
   ["misfit", COLOURS.misfit]].forEach(([label, c]) => {
    const s = document.createElement("span");
    s.innerHTML = `<i class="dot" style="background:${c}"></i> ${label}`;
    leg.appendChild(s);
  });
  const s = document.createElement("span");
  s.textContent = `ellipses: 2-sigma x ${MAGNIFY}; grey: lines sailed; blue: next line`;
  leg.appendChild(s);
}

function render(doc) {
  document.getElementById("state").textContent =
    ` ${doc.pass}: ${doc.state}${doc.final ? " (final)" : ""}, ${doc.lines_seen} line(s) seen,` +
    ` update ${doc.update}, ${doc.time_utc}`;
  const next = document.getElementById("next");
  next.className = doc.done ? "done" : "";
  if (doc.done) {
    next.textContent = "Done: every sensor is inside the target.";
  } else if (doc.next_line) {
    const n = doc.next_line, fb = n.from_boat;
    next.textContent = `Next line: heading ${fmt(n.heading_deg, 0)} deg, ` +
      `${fmt(n.length_m, 0)} m` + (fb ? `; its start ${fmt(fb.distance_m, 0)} m from the ` +
      `boat at bearing ${fmt(fb.bearing_deg, 0)} deg` : "") +
      `. For ${n.serves.join(" ") || "-"}. (${n.remaining_lines} line(s) left)`;
  } else {
    next.textContent = `No next line: ${doc.why_no_line}`;
  }
  drawMap(doc);
  const body = document.querySelector("#short tbody");
  body.innerHTML = "";
  const short = doc.sensors.filter(s => doc.short.includes(s.sensor_id));
  document.getElementById("nshort").textContent = `(${short.length} of ${doc.sensors.length})`;
  short.forEach(s => {
    const tr = document.createElement("tr");
    tr.className = "short-row";
    [s.sensor_id, s.status, fmt(s.sigma_position_m, 3), fmt(s.sigma_attitude_deg, 2),
     s.note].forEach((v, k) => {
      const td = document.createElement("td");
      if (k === 2 || k === 3) td.className = "n";
      td.textContent = v;
      tr.appendChild(td);
    });
    body.appendChild(tr);
  });
  const log = document.getElementById("log");
  log.innerHTML = "";
  doc.log.slice().reverse().forEach(e => {
    const d = document.createElement("div");
    d.textContent = `${e.time_utc.slice(11, 19)} ${e.kind}: ${e.message}`;
    log.appendChild(d);
  });
}

async function refresh() {
  try {
    const r = await fetch("live.json", {cache: "no-store"});
    if (r.ok) {
      const body = await r.text();
      if (body !== shown) { shown = body; render(JSON.parse(body)); }
    }
  } catch (err) {
    document.getElementById("state").textContent = ` cannot read live.json (${err})`;
  }
  setTimeout(refresh, REFRESH_MS);
}
refresh();
</script>
</body></html>
"""
)
