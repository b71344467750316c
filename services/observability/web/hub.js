// Location hub panels of the dashboard (docs/hub.md): the hub's zones drawn
// on the map, a list of fence events as they happen, a playback of a tag's
// stored track, and every tag where it was at an instant of the past. Reads the hub's omlox API; the hub is at ?hub=URL, or
// on port 8081 of this host. A read token, where the hub needs one, is
// ?hub_token=TOKEN. Without a hub the panel says so and the rest works.
"use strict";

const hub = {
  base: new URLSearchParams(location.search).get("hub") ||
        `${location.protocol}//${location.hostname}:8081`,
  token: new URLSearchParams(location.search).get("hub_token") || "",
  events: [],
  timer: null,
};
const HUB_EVENTS_SHOWN = 20;
const HUB_REFRESH_MS = 5000;

async function hubJson(path) {
  const headers = hub.token ? { Authorization: `Bearer ${hub.token}` } : {};
  const response = await fetch(hub.base + path, { cache: "no-store", headers });
  if (!response.ok) throw new Error(`${path}: HTTP ${response.status}`);
  return response.json();
}

function hubPanel() {
  const side = document.querySelector("main .side");
  const panel = document.createElement("section");
  panel.className = "panel";
  panel.id = "hub-panel";
  panel.innerHTML = `
    <h2>Zones and events <span id="hub-state" class="pill pill-wait">hub…</span></h2>
    <table id="fence-events">
      <thead><tr><th>time</th><th>tag</th><th>event</th><th>zone</th></tr></thead>
      <tbody></tbody>
    </table>
    <p id="no-fence-events" class="muted">No fence events yet.</p>
    <h2>Playback</h2>
    <div class="playback">
      <select id="playback-tag" aria-label="tag"></select>
      <label>last <input id="playback-minutes" type="number" min="1" max="1440" value="10"> min</label>
      <button id="playback-run" type="button">Replay</button>
      <input id="playback-scrub" type="range" min="0" max="1000" value="1000" aria-label="time">
      <span id="playback-time" class="muted"></span>
    </div>
    <h2>Back in time</h2>
    <div class="playback">
      <input id="snapshot-at" type="datetime-local" step="1" aria-label="instant (UTC)">
      <button id="snapshot-run" type="button">All tags then</button>
      <button id="snapshot-clear" type="button">Clear</button>
      <span id="snapshot-info" class="muted"></span>
    </div>`;
  side.appendChild(panel);
}

function layer(id, before) {
  const svg = document.getElementById("map");
  let g = document.getElementById(id);
  if (!g) {
    g = document.createElementNS(SVG_NS, "g");
    g.id = id;
    svg.insertBefore(g, document.getElementById(before));
  }
  return g;
}

function drawZones(fences) {
  const g = layer("zones", "estimates");
  g.replaceChildren();
  for (const f of fences) {
    const z = el("g", { class: "zone", "data-zone-id": f.id }, g);
    let lx, ly;
    if (f.region.type === "Polygon") {
      const ring = f.region.coordinates[0];
      el("polygon", { points: ring.map((p) => `${mx(p[0])},${my(p[1])}`).join(" ") }, z);
      lx = Math.min(...ring.map((p) => p[0]));
      ly = Math.max(...ring.map((p) => p[1]));
    } else {
      const [cx, cy] = f.region.coordinates;
      el("circle", { cx: mx(cx), cy: my(cy), r: f.radius }, z);
      lx = cx - f.radius;
      ly = cy + f.radius;
    }
    text(z, mx(lx) + 0.1, my(ly) + 0.45, f.name || f.id, "zone-label")
      .setAttribute("font-size", (view.markSize || 0.1) * 3);
  }
}

function drawEvents() {
  const body = document.querySelector("#fence-events tbody");
  body.replaceChildren();
  for (const e of hub.events.slice(0, HUB_EVENTS_SHOWN)) {
    const row = document.createElement("tr");
    row.dataset.event = e.event_type;
    const time = (e.entry_time || e.exit_time || "").replace("T", " ").slice(0, 19);
    cell(row, time);
    cell(row, e.trackable_id);
    cell(row, e.event_type === "region_entry" ? "entered" : "left",
         e.event_type === "region_entry" ? "ok" : "bad");
    cell(row, e.fence_id);
    body.appendChild(row);
  }
  document.getElementById("no-fence-events").classList.toggle("hidden", hub.events.length > 0);
}

function setHubState(label, cls) {
  const pill = document.getElementById("hub-state");
  pill.textContent = label;
  pill.className = "pill " + cls;
}

function followHub() {
  const url = hub.base.replace(/^http/, "ws") + "/v2/ws/socket";
  const ws = new WebSocket(url);
  ws.onopen = () => {
    const params = hub.token ? { token: hub.token } : {};
    ws.send(JSON.stringify({ event: "subscribe", topic: "fence_events", params }));
    setHubState("hub live", "pill-ok");
  };
  ws.onmessage = (m) => {
    const msg = JSON.parse(m.data);
    if (msg.event !== "message") return;
    hub.events = msg.payload.slice().reverse().concat(hub.events).slice(0, 200);
    drawEvents();
    refreshTrackables().catch(() => {});
  };
  ws.onclose = () => {
    setHubState("hub offline", "pill-bad");
    setTimeout(followHub, 3000);
  };
}

// Tags first seen after the page loaded join the playback list too.
async function refreshTrackables() {
  const trackables = await hubJson("/v2/trackables");
  const select = document.getElementById("playback-tag");
  const chosen = select.value;
  const have = new Set([...select.options].map((o) => o.value));
  for (const t of trackables) {
    if (have.has(t.id)) continue;
    const option = document.createElement("option");
    option.value = option.textContent = t.id;
    select.appendChild(option);
  }
  if (chosen) select.value = chosen;
}

async function replay() {
  const tag = document.getElementById("playback-tag").value;
  const minutes = Number(document.getElementById("playback-minutes").value) || 10;
  if (!tag) return;
  // The tag's own clock: a simulated site runs ahead of the wall clock.
  const newest = await hubJson(`/v2/trackables/${encodeURIComponent(tag)}/location`);
  const to = Date.parse(newest.timestamp_generated) / 1000;
  const track = await hubJson(`/v2/trackables/${encodeURIComponent(tag)}/locations` +
                              `?from=${to - minutes * 60}&to=${to}&limit=100000`);
  const g = layer("playback", "estimates");
  g.replaceChildren();
  g.dataset.tagId = tag;
  g.dataset.points = String(track.length);
  if (!track.length) {
    document.getElementById("playback-time").textContent = `no locations of ${tag} in the last ${minutes} min`;
    return;
  }
  const pts = track.map((l) => l.position.coordinates);
  el("polyline", { class: "playback-track", points: pts.map((p) => `${mx(p[0])},${my(p[1])}`).join(" ") }, g);
  const dot = el("circle", { class: "playback-dot", r: (view.markSize || 0.1) * 2 }, g);
  const scrub = document.getElementById("playback-scrub");
  const show = (i) => {
    const p = pts[i];
    dot.setAttribute("cx", mx(p[0]));
    dot.setAttribute("cy", my(p[1]));
    document.getElementById("playback-time").textContent =
      track[i].timestamp_generated.replace("T", " ").slice(0, 19);
  };
  scrub.max = String(pts.length - 1);
  scrub.oninput = () => { clearInterval(hub.timer); show(Number(scrub.value)); };
  let i = 0;
  clearInterval(hub.timer);
  hub.timer = setInterval(() => {
    show(i);
    scrub.value = String(i);
    if (++i >= pts.length) clearInterval(hub.timer);
  }, Math.max(20, 10000 / pts.length));  // about ten seconds per replay
}

// Every tag's newest stored location at the chosen instant (UTC, as the
// event times are shown), at most a minute old, drawn over the live map.
async function snapshot() {
  const value = document.getElementById("snapshot-at").value;
  const info = document.getElementById("snapshot-info");
  if (!value) {
    info.textContent = "choose an instant";
    return;
  }
  const at = Date.parse(value + "Z") / 1000;
  const locations = await hubJson(`/v2/locations?at=${at}&max_age=60`);
  const g = layer("snapshot", "estimates");
  g.replaceChildren();
  g.dataset.at = String(at);
  for (const l of locations) {
    const [x, y] = l.position.coordinates;
    const dot = el("circle", { class: "snapshot-dot", cx: mx(x), cy: my(y),
                               r: (view.markSize || 0.1) * 1.5 }, g);
    dot.dataset.tagId = l.provider_id;
    el("title", {}, dot).textContent = `${l.provider_id} at ${l.timestamp_generated}`;
  }
  // From the instant asked for: the input drops ":00" seconds from its value.
  info.textContent = `${locations.length} tags at ${new Date(at * 1000).toISOString().slice(0, 19).replace("T", " ")}`;
}

async function startHub() {
  while (!document.getElementById("estimates")) await new Promise((r) => setTimeout(r, 200));
  hubPanel();
  document.getElementById("playback-run").onclick = () => replay().catch((e) => {
    document.getElementById("playback-time").textContent = `replay failed: ${e.message}`;
  });
  document.getElementById("snapshot-run").onclick = () => snapshot().catch((e) => {
    document.getElementById("snapshot-info").textContent = `failed: ${e.message}`;
  });
  document.getElementById("snapshot-clear").onclick = () => {
    layer("snapshot", "estimates").replaceChildren();
    document.getElementById("snapshot-info").textContent = "";
  };
  for (;;) {
    try {
      const fences = await hubJson("/v2/fences");
      drawZones(fences);
      await refreshTrackables();
      for (const f of fences) hub.events.push(...await hubJson(`/v2/fences/${encodeURIComponent(f.id)}/events?limit=${HUB_EVENTS_SHOWN}`));
      hub.events.sort((a, b) => (b.entry_time || b.exit_time).localeCompare(a.entry_time || a.exit_time));
      drawEvents();
      break;
    } catch (e) {
      setHubState("no hub", "pill-bad");
      await new Promise((r) => setTimeout(r, 5000));
    }
  }
  followHub();
  // Zones created, changed or deleted over the API, and new tags, show up
  // within one refresh.
  setInterval(() => {
    hubJson("/v2/fences").then(drawZones).catch(() => {});
    refreshTrackables().catch(() => {});
  }, HUB_REFRESH_MS);
}

startHub();
