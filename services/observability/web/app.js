// LANDMARC dashboard: draws what the accuracy monitor's JSON API reports and
// follows its live stream (/api/events). Plain browser JavaScript, no
// libraries, so the page works without internet access.
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
const STALE_AFTER_S = 30;      // a tag not updated for this long is drawn faded
const NO_DATA_AFTER_S = 15;    // no estimate at all for this long: warn the operator
const POLL_INTERVAL_MS = 2000; // used only where the live stream is unavailable
const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf",
                 "#8c564b", "#e377c2", "#bcbd22", "#7f7f7f"];

const view = {
  site: null,
  frame: null,            // map frame in metres
  snapshot: null,         // latest {estimates, accuracy, alarms}
  receivedAt: 0,          // performance.now() when the snapshot arrived
  connection: "connecting",
  colours: new Map(),
};

function el(name, attrs, parent) {
  const node = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

function text(parent, x, y, content, cls) {
  const t = el("text", { x, y, class: cls }, parent);
  t.textContent = content;
  return t;
}

function fmt(v, digits = 2) {
  return v === null || v === undefined || !isFinite(v) ? "–" : Number(v).toFixed(digits);
}

function colourOf(tagId) {
  if (!view.colours.has(tagId)) view.colours.set(tagId, PALETTE[view.colours.size % PALETTE.length]);
  return view.colours.get(tagId);
}

async function getJson(path) {
  const response = await fetch(path, { cache: "no-store" });
  if (!response.ok) throw new Error(`${path}: HTTP ${response.status}`);
  return response.json();
}

// ---- site map --------------------------------------------------------------

function siteFrame(site) {
  const b = site.bounds || { min_x: 0, min_y: 0, max_x: 10, max_y: 10 };
  const pad = Math.max(0.8, 0.06 * Math.max(b.max_x - b.min_x, b.max_y - b.min_y));
  return {
    minX: b.min_x - pad, maxX: b.max_x + pad,
    minY: b.min_y - pad, maxY: b.max_y + pad,
  };
}

// Site y grows upwards, SVG y downwards.
function mx(x) { return x; }
function my(y) { return view.frame.maxY - y; }

function drawSite() {
  const svg = document.getElementById("map");
  const f = view.frame;
  svg.setAttribute("viewBox", `${f.minX} ${my(f.maxY)} ${f.maxX - f.minX} ${f.maxY - f.minY}`);
  svg.setAttribute("preserveAspectRatio", "xMidYMid meet");
  svg.replaceChildren();
  const span = Math.max(f.maxX - f.minX, f.maxY - f.minY);
  const step = span > 60 ? 10 : span > 25 ? 5 : 1;
  document.getElementById("map-scale").textContent = `(grid ${step} m, to scale)`;
  const grid = el("g", { class: "grid" }, svg);
  for (let x = Math.ceil(f.minX / step) * step; x <= f.maxX; x += step) {
    el("line", { x1: mx(x), y1: my(f.minY), x2: mx(x), y2: my(f.maxY), class: "grid-line" }, grid);
    text(grid, mx(x) + 0.05, my(f.minY) - 0.08, `${x}`, "grid-label").setAttribute("font-size", 0.2 * step);
  }
  for (let y = Math.ceil(f.minY / step) * step; y <= f.maxY; y += step) {
    el("line", { x1: mx(f.minX), y1: my(y), x2: mx(f.maxX), y2: my(y), class: "grid-line" }, grid);
    text(grid, mx(f.minX) + 0.05, my(y) - 0.05, `${y}`, "grid-label").setAttribute("font-size", 0.2 * step);
  }
  const size = Math.max(0.06, span / 90);
  const refs = el("g", { id: "references" }, svg);
  for (const r of view.site.reference_tags) {
    if (!r.position) continue;
    el("circle", { cx: mx(r.position.x), cy: my(r.position.y), r: size, class: "reference",
                   "data-reference-id": r.id }, refs);
    text(refs, mx(r.position.x) + size * 1.3, my(r.position.y) + size * 2.6, r.id, "ref-label")
      .setAttribute("font-size", size * 1.9);
  }
  const readers = el("g", { id: "readers" }, svg);
  for (const r of view.site.readers) {
    if (!r.position) continue;
    const s = size * 2.6;
    el("rect", { x: mx(r.position.x) - s / 2, y: my(r.position.y) - s / 2, width: s, height: s,
                 class: "reader", "data-reader-id": r.id }, readers);
    text(readers, mx(r.position.x) + s * 0.7, my(r.position.y) - s * 0.5, r.id, "reader-label")
      .setAttribute("font-size", size * 2.6);
  }
  el("g", { id: "estimates" }, svg);
  view.markSize = size;
}

function drawEstimates(estimates) {
  const layer = document.getElementById("estimates");
  if (!layer) return;
  layer.replaceChildren();
  const s = view.markSize;
  for (const tag of estimates.tags) {
    if (tag.kind !== "tracking") continue;
    const colour = colourOf(tag.tag_id);
    const g = el("g", { class: "tag" + (tag.age_s > STALE_AFTER_S ? " stale" : ""),
                        "data-tag-id": tag.tag_id }, layer);
    if (tag.track.length > 1) {
      el("polyline", { class: "track", stroke: colour,
                       points: tag.track.map((p) => `${mx(p[0])},${my(p[1])}`).join(" ") }, g);
    }
    const p = tag.position;
    if (tag.truth) {
      const t = tag.truth;
      el("line", { x1: mx(p.x), y1: my(p.y), x2: mx(t.x), y2: my(t.y), class: "error-line" }, g);
      const c = s * 1.1;
      el("path", { class: "truth-mark",
                   d: `M${mx(t.x) - c} ${my(t.y) - c}L${mx(t.x) + c} ${my(t.y) + c}` +
                      `M${mx(t.x) + c} ${my(t.y) - c}L${mx(t.x) - c} ${my(t.y) + c}` }, g);
    }
    if (tag.estimated_error_m !== null && tag.estimated_error_m > 0) {
      // The algorithm's own error radius (LocationEstimate.error_m), in metres.
      el("circle", { cx: mx(p.x), cy: my(p.y), r: Math.abs(mx(p.x + tag.estimated_error_m) - mx(p.x)),
                     class: "error-estimate", stroke: colour }, g);
    }
    el("circle", { cx: mx(p.x), cy: my(p.y), r: s * 1.6, class: "estimate", fill: colour }, g);
    const label = text(g, mx(p.x) + s * 1.9, my(p.y) - s * 1.2, tag.tag_id, "tag-label");
    label.setAttribute("fill", colour);
    label.setAttribute("font-size", s * 2.8);
    label.setAttribute("stroke-width", s * 0.5);
  }
}

function markAlarmed(alarms) {
  const active = new Set(alarms.alarms.filter((a) => a.active).map((a) => a.subject));
  for (const node of document.querySelectorAll("[data-reader-id]"))
    node.classList.toggle("alarm", active.has(node.getAttribute("data-reader-id")));
  for (const node of document.querySelectorAll("[data-reference-id]"))
    node.classList.toggle("alarm", active.has(node.getAttribute("data-reference-id")));
}

// ---- accuracy: figures and CDF in the paper's style --------------------------

function drawAccuracy(accuracy) {
  const figures = document.getElementById("accuracy-figures");
  const recent = accuracy.recent;
  const loo = accuracy.scopes["reference-loo"];
  const parts = [];
  if (recent.count > 0) {
    parts.push(`<span>errors <b>${recent.count}</b></span>`,
               `<span>mean <b>${fmt(recent.mean_m)}</b> m</span>`,
               `<span>p50 <b>${fmt(recent.p50_m)}</b> m</span>`,
               `<span>p90 <b>${fmt(recent.p90_m)}</b> m</span>`,
               `<span>max <b>${fmt(recent.max_m)}</b> m</span>`);
  } else {
    parts.push(`<span class="muted">No tracking tag with a known true position yet.</span>`);
  }
  if (loo && loo.count > 0)
    parts.push(`<span>reference leave-one-out p90 <b>${fmt(loo.p90_m)}</b> m</span>`);
  figures.innerHTML = parts.join("");

  const series = [];
  if (accuracy.cdf.tracking.length)
    series.push({ name: `tracking tags (${recent.count})`, points: accuracy.cdf.tracking, colour: "#1f77b4" });
  if (accuracy.cdf.reference_loo.length)
    series.push({ name: `reference tags, leave-one-out (${accuracy.cdf.reference_loo.length})`,
                  points: accuracy.cdf.reference_loo, colour: "#ff7f0e" });
  drawCdf(series);
}

function drawCdf(series) {
  const svg = document.getElementById("cdf");
  const W = 420, H = 240, L = 46, R = 12, T = 10, B = 36;
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.replaceChildren();
  let maxErr = 2;
  for (const s of series) for (const [e] of s.points) maxErr = Math.max(maxErr, e);
  const step = maxErr > 10 ? 2 : maxErr > 4 ? 1 : 0.5;
  maxErr = Math.ceil(maxErr / step) * step;
  const x = (e) => L + (e / maxErr) * (W - L - R);
  const y = (f) => H - B - f * (H - T - B);
  for (let e = 0; e <= maxErr + 1e-9; e += step) {
    el("line", { x1: x(e), y1: y(0), x2: x(e), y2: y(1), class: "cdf-grid" }, svg);
    const t = text(svg, x(e), H - B + 14, `${+e.toFixed(1)}`, "cdf-text");
    t.setAttribute("text-anchor", "middle");
  }
  for (let p = 0; p <= 100; p += 20) {
    el("line", { x1: x(0), y1: y(p / 100), x2: x(maxErr), y2: y(p / 100), class: "cdf-grid" }, svg);
    const t = text(svg, L - 6, y(p / 100) + 4, `${p}%`, "cdf-text");
    t.setAttribute("text-anchor", "end");
  }
  el("line", { x1: x(0), y1: y(0), x2: x(maxErr), y2: y(0), class: "axis" }, svg);
  el("line", { x1: x(0), y1: y(0), x2: x(0), y2: y(1), class: "axis" }, svg);
  const xl = text(svg, (L + W - R) / 2, H - 4, "Error distance (m)", "cdf-text");
  xl.setAttribute("text-anchor", "middle");
  const yl = text(svg, 12, (T + H - B) / 2, "Cumulative percentile", "cdf-text");
  yl.setAttribute("text-anchor", "middle");
  yl.setAttribute("transform", `rotate(-90 12 ${(T + H - B) / 2})`);
  if (!series.length) {
    const t = text(svg, (L + W - R) / 2, (T + H - B) / 2, "no errors yet", "cdf-text");
    t.setAttribute("text-anchor", "middle");
    return;
  }
  series.forEach((s, i) => {
    let d = `M${x(0)} ${y(0)}`;
    let prev = 0;
    for (const [e, f] of s.points) {
      d += `L${x(e)} ${y(prev)}L${x(e)} ${y(f)}`;
      prev = f;
    }
    el("path", { d, class: "cdf-line", stroke: s.colour, "data-series": s.name }, svg);
    // Top left stays clear: a CDF rises to the right.
    const t = text(svg, x(0) + 8, y(0.95 - 0.09 * i), s.name, "cdf-text");
    t.setAttribute("fill", s.colour);
  });
}

// ---- tables ----------------------------------------------------------------

function cell(row, content, cls) {
  const td = document.createElement("td");
  td.textContent = content;
  if (cls) td.className = cls;
  row.appendChild(td);
  return td;
}

function drawAlarms(alarms) {
  const body = document.querySelector("#alarms tbody");
  body.replaceChildren();
  for (const a of alarms.alarms) {
    const row = document.createElement("tr");
    row.className = a.active ? "alarm-active" : "alarm-cleared";
    row.setAttribute("data-alarm", `${a.kind}/${a.subject}`);
    cell(row, a.active ? "RAISED" : "cleared");
    cell(row, a.kind.replaceAll("_", " "));
    cell(row, a.subject);
    cell(row, a.active ? fmt(a.raised_s, 1) : `${fmt(a.raised_s, 1)} – ${fmt(a.cleared_s, 1)}`);
    cell(row, `${fmt(a.value)} / ${fmt(a.limit)}`);
    body.appendChild(row);
    const detail = document.createElement("tr");
    detail.className = row.className;
    const td = cell(detail, a.message, "message");
    td.colSpan = 5;
    body.appendChild(detail);
  }
  const count = document.getElementById("alarm-count");
  count.textContent = `${alarms.active} active`;
  count.className = "pill " + (alarms.active ? "pill-bad" : "pill-ok");
  document.getElementById("no-alarms").style.display = alarms.alarms.length ? "none" : "";
}

function drawTagTable(estimates) {
  const body = document.querySelector("#tags tbody");
  body.replaceChildren();
  for (const tag of estimates.tags) {
    if (tag.kind !== "tracking") continue;
    const row = document.createElement("tr");
    const name = cell(row, tag.tag_id);
    name.style.color = colourOf(tag.tag_id);
    cell(row, `${fmt(tag.position.x)}, ${fmt(tag.position.y)}`);
    cell(row, fmt(tag.error_m));
    cell(row, `${fmt(tag.age_s, 0)} s ago`);
    body.appendChild(row);
  }
  for (const id of estimates.not_yet_estimated) {
    const row = document.createElement("tr");
    cell(row, id);
    cell(row, "not located yet").colSpan = 3;
    row.className = "muted";
    body.appendChild(row);
  }
}

// ---- status and live updates -------------------------------------------------

function render(snapshot) {
  view.snapshot = snapshot;
  view.receivedAt = performance.now();
  drawEstimates(snapshot.estimates);
  drawAccuracy(snapshot.accuracy);
  drawAlarms(snapshot.alarms);
  drawTagTable(snapshot.estimates);
  markAlarmed(snapshot.alarms);
  const t = snapshot.estimates.latest_t_s;
  document.getElementById("site-time").textContent = t === null ? "" : `site time ${fmt(t, 1)} s`;
  updateStatus();
}

function setBanner(message, bad) {
  const banner = document.getElementById("banner");
  banner.textContent = message || "";
  banner.classList.toggle("hidden", !message);
  banner.classList.toggle("bad", !!bad);
}

function updateStatus() {
  const pill = document.getElementById("connection");
  const labels = { live: ["live", "pill-ok"], polling: ["polling", "pill-ok"],
                   connecting: ["connecting…", "pill-wait"], lost: ["disconnected", "pill-bad"] };
  const [label, cls] = labels[view.connection];
  pill.textContent = label;
  pill.className = "pill " + cls;
  document.body.setAttribute("data-connection", view.connection);
  if (view.connection === "lost") {
    setBanner("Connection to the accuracy monitor lost; retrying…", true);
    return;
  }
  const s = view.snapshot;
  if (!view.site || !s) {
    setBanner("Waiting for data from the accuracy monitor…");
    return;
  }
  if (s.estimates.data_age_s === null) {
    setBanner("No location estimates received yet: waiting for the readers, gateway and locator.");
    return;
  }
  const age = s.estimates.data_age_s + (performance.now() - view.receivedAt) / 1000;
  if (age > NO_DATA_AFTER_S) {
    setBanner(`No new location estimates for ${Math.round(age)} s: check the readers, gateway and locator.`, true);
    return;
  }
  setBanner(null);
}

async function poll() {
  try {
    const [estimates, accuracy, alarms] = await Promise.all(
      [getJson("/api/estimates"), getJson("/api/accuracy"), getJson("/api/alarms")]);
    if (view.connection !== "live") view.connection = "polling";
    render({ estimates, accuracy, alarms });
  } catch (e) {
    if (view.connection !== "live") view.connection = "lost";
    updateStatus();
  }
}

function follow() {
  if (!window.EventSource) {
    setInterval(poll, POLL_INTERVAL_MS);
    return;
  }
  const source = new EventSource("/api/events");
  source.addEventListener("open", () => { view.connection = "live"; updateStatus(); });
  source.addEventListener("error", () => { view.connection = "lost"; updateStatus(); });
  let snapshots = 0;
  source.addEventListener("snapshot", (event) => {
    view.connection = "live";
    document.body.dataset.snapshots = String(++snapshots);
    render(JSON.parse(event.data));
  });
}

async function start() {
  setInterval(updateStatus, 1000);
  for (;;) {
    try {
      view.site = await getJson("/api/site");
      break;
    } catch (e) {
      view.connection = "lost";
      updateStatus();
      await new Promise((r) => setTimeout(r, POLL_INTERVAL_MS));
    }
  }
  document.getElementById("site-name").textContent = view.site.name;
  document.title = `LANDMARC: ${view.site.name}`;
  view.frame = siteFrame(view.site);
  drawSite();
  view.connection = "connecting";
  await poll();
  follow();
}

start();
