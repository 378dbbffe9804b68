// The swarm view: draws the scene, robots and pieces the server streams over its WebSocket
// (a snapshot, then frames of what changed), and sends back only the page's commands.
"use strict";
(() => {
  const ROBOT = {bidding: "#90a4ae", committed: "#1e88e5", carrying: "#fb8c00",
                 waiting: "#fdd835", dead: "#212121"};
  const PIECE = {"released": "#bdbdbd", "won": "#64b5f6", "picked up": "#ffb74d",
                 "on time": "#43a047", "late": "#8e24aa", "missed": "#e53935"};
  const RATE_WINDOW = 5;  // time units a point of the messages plot counts over
  const $ = (id) => document.getElementById(id);
  const AHEAD = 40;  // cells of a robot's path ahead drawn
  const LINK_ROWS = 8;  // robots listed under the links that drop messages
  const RATE_WALL = 3;  // wall seconds the shown rate of the swarm's clock is taken over
  const view = {scene: null, mode: null, robots: {}, pieces: {}, paths: {}, counts: {},
                series: [], selected: null, dirty: true, end: 0, clock: [],
                links: {}};
  // what the page drew last, for whoever watches it (robot id -> canvas pixels)
  window.gcbhaView = {frames: 0, drawn: {}, pieceAt: {}, dropped: 0};
  const canvas = $("map"), ctx = canvas.getContext("2d");
  let cell = 8, still = null, socket = null;

  function connect() {
    const token = new URLSearchParams(location.search).get("token");
    const url = `ws://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
    socket = new WebSocket(url);
    socket.onmessage = (ev) => receive(JSON.parse(ev.data));
    socket.onclose = () => { $("status").textContent = "disconnected"; };
  }
  function send(cmd) { if (socket && socket.readyState === 1) socket.send(JSON.stringify(cmd)); }

  function receive(m) {
    window.gcbhaView.frames += 1;
    if (m.kind === "hello") return hello(m);
    if (m.wall !== undefined) wall(m);
    if (m.kind === "snapshot") {
      view.robots = m.robots; view.pieces = m.pieces; view.counts = m.counts;
      view.series = m.series;
      if (m.paths) view.paths = m.paths;
      view.links = m.links || {};
    } else if (m.kind === "delta") {
      Object.assign(view.robots, m.robots || {});
      Object.assign(view.pieces, m.pieces || {});
      Object.assign(view.paths, m.paths || {});
      Object.assign(view.links, m.links || {});
      if (m.counts) view.counts = m.counts;
      if (m.series) {  // (points a snapshot already brought are not added twice)
        const last = view.series.length ? view.series[view.series.length - 1][0] : -Infinity;
        view.series = view.series.concat(m.series.filter((p) => p[0] > last));
      }
    } else if (m.kind === "robot") {
      return detail(m);
    } else if (m.kind === "clock") {
      return clock(m.clock);
    }
    view.dirty = true;
  }

  function wall(m) {  // (wall s, swarm time) of the latest frames, for the rate shown
    const t = m.counts ? m.counts.t : view.counts.t;
    view.clock.push([m.wall, t === undefined ? 0 : t]);
    while (view.clock.length > 2 && m.wall - view.clock[0][0] > RATE_WALL) view.clock.shift();
    view.wall = m.wall;
  }

  function hello(m) {
    view.scene = m.scene; view.mode = m.mode; view.end = m.end || 0;
    if (m.paths) view.paths = m.paths;
    $("mode").textContent = m.mode === "live" ? "live run" : `report ${m.source}`;
    if (m.mode === "report") {
      $("report-controls").hidden = false;
      $("slider").max = String(m.end);
    } else if (m.clock.virtual) {
      $("live-controls").hidden = false;
      clock(m.clock);
    }
    layout();
    legend();
  }

  function clock(c) {
    $("pause").textContent = c.paused ? "play" : "pause";
    $("speed").value = c.speed === null ? "max" : String(c.speed);
    $("status").textContent = c.paused ? "paused" : "";
  }

  function layout() {
    const s = view.scene;
    const box = $("map-box").clientWidth || 600;
    cell = Math.max(2, Math.floor(Math.min(box / s.width, (innerHeight - 90) / s.height)));
    canvas.width = s.width * cell; canvas.height = s.height * cell;
    still = document.createElement("canvas");
    still.width = canvas.width; still.height = canvas.height;
    const g = still.getContext("2d");
    g.fillStyle = "#fff"; g.fillRect(0, 0, still.width, still.height);
    g.fillStyle = "#6d4c41";
    for (const [x, y, w, h] of s.shelves) g.fillRect(x * cell, y * cell, w * cell, h * cell);
    g.fillStyle = "#26a69a";
    for (const [x, y] of s.stations) g.fillRect(x * cell, y * cell, cell, cell);
    view.dirty = true;
  }

  function legend() {
    const box = $("legend"); box.replaceChildren();
    const item = (colour, text) => {
      const span = document.createElement("span"), i = document.createElement("i");
      i.style.background = colour; span.append(i, text); box.appendChild(span);
    };
    for (const [k, c] of Object.entries(ROBOT)) item(c, "robot " + k);
    box.appendChild(document.createElement("br"));
    for (const [k, c] of Object.entries(PIECE)) item(c, "piece " + k);
    item("#6d4c41", "shelf"); item("#26a69a", "station");
  }

  function draw() {
    requestAnimationFrame(draw);
    if (!view.dirty || !view.scene) return;
    view.dirty = false;
    ctx.drawImage(still, 0, 0);
    const pieceAt = {};
    for (const p of view.scene.pieces) {
      const st = view.pieces[p.id];
      if (!st || !(st[0] in PIECE)) continue;
      const [x, y] = st[0] === "on time" || st[0] === "late" ? p.delivery : p.pickup;
      ctx.fillStyle = PIECE[st[0]];
      ctx.fillRect(x * cell + cell * 0.2, y * cell + cell * 0.2, cell * 0.6, cell * 0.6);
      (pieceAt[`${x},${y}`] = pieceAt[`${x},${y}`] || []).push(p.id);
    }
    window.gcbhaView.pieceAt = pieceAt;
    const drawn = {};
    for (const r of view.scene.robots) {
      const row = view.robots[r.id];
      if (!row) continue;
      const [x, y, state, version, at] = row;
      const path = view.paths[r.id];  // (its path of that version, from where it is)
      const ahead = path && path[0] === version ? path[1].slice(at, at + AHEAD) : [];
      const half = r.size / 2;
      if (ahead.length) {
        ctx.strokeStyle = r.id === view.selected ? "#d81b60" : "rgba(30,136,229,0.45)";
        ctx.lineWidth = Math.max(1, cell / 4);
        ctx.beginPath();
        ctx.moveTo((x + half) * cell, (y + half) * cell);
        for (const [ax, ay] of ahead) ctx.lineTo((ax + half) * cell, (ay + half) * cell);
        ctx.stroke();
      }
      ctx.fillStyle = ROBOT[state] || "#000";
      ctx.fillRect(x * cell, y * cell, r.size * cell, r.size * cell);
      ctx.lineWidth = r.id === view.selected ? 2 : 1;
      ctx.strokeStyle = r.id === view.selected ? "#d81b60" : "#000";
      ctx.strokeRect(x * cell, y * cell, r.size * cell, r.size * cell);
      if (cell >= 7) {
        ctx.fillStyle = "#000"; ctx.font = `${Math.min(11, cell + 2)}px sans-serif`;
        ctx.fillText(String(r.id), (x + r.size) * cell + 1, y * cell);
      }
      drawn[r.id] = [(x + half) * cell, (y + half) * cell, state];
    }
    window.gcbhaView.drawn = drawn;
    side();
  }

  function side() {
    const c = view.counts;
    const num = (v, d = 1) => (v === null || v === undefined ? "-" : Number(v).toFixed(d));
    $("t").textContent = num(c.t);
    if (view.mode === "live" && view.wall !== undefined) {
      const [w0, t0] = view.clock[0], [w1, t1] = view.clock[view.clock.length - 1];
      $("wall").textContent = w1 > w0 ? `${num(view.wall)} (${num((t1 - t0) / (w1 - w0), 2)})`
        : num(view.wall);
    }
    $("heard").textContent = c.heard === undefined ? "-" : c.heard;
    $("robots").textContent = c.robots;
    $("executing").textContent = c.executing;
    $("committed").textContent = `${c.committed} / ${c.tasks}`;
    $("delivered").textContent = c.delivered;
    $("on_time").textContent = c.on_time;
    $("late").textContent = c.late;
    $("missed").textContent = c.missed;
    $("messages").textContent = c.lost === null ? `${c.sent}` : `${c.sent} / ${c.lost}`;
    $("consensus").textContent = c.consensus_at === null ? "not yet" : `t=${num(c.consensus_at)}`;
    if (view.mode === "live" && c.over) $("status").textContent = "the run is over";
    if (view.mode === "report") $("slider").value = String(c.t);
    links();
    plot($("plot-ontime"), view.series.map(([t, n]) => [t, n]));
    const rate = [];  // over windows of RATE_WINDOW time units at least
    for (let i = 1, k = 0; i < view.series.length; i++) {
      while (k < i - 1 && view.series[i][0] - view.series[k + 1][0] >= RATE_WINDOW) k++;
      const [t0, , s0] = view.series[k], [t1, , s1] = view.series[i];
      if (s0 !== null && s1 !== null && t1 - t0 >= RATE_WINDOW) rate.push([t1, (s1 - s0) / (t1 - t0)]);
    }
    plot($("plot-messages"), rate, view.mode === "report" ? "not recorded in a report" : "");
  }

  function links() {  // the robots whose links in dropped the most
    const rows = Object.entries(view.links).map(([id, d]) => [id, d, d[0] + d[1] + d[2]])
      .filter((r) => r[2] > 0).sort((a, b) => b[2] - a[2] || a[0] - b[0]).slice(0, LINK_ROWS);
    const body = $("links-rows"); body.replaceChildren();
    for (const [id, d] of rows) {
      const tr = body.insertRow(); tr.insertCell().textContent = id;
      for (const n of d) tr.insertCell().textContent = n;
    }
    $("links").hidden = !rows.length;
    $("links-none").hidden = rows.length > 0;
    $("links-none").textContent = view.mode === "report" ? "not recorded in a report"
      : "none dropped";
  }

  function plot(cv, pts, empty) {
    cv.width = cv.clientWidth || 300; cv.height = cv.clientHeight || 90;
    const g = cv.getContext("2d");
    g.clearRect(0, 0, cv.width, cv.height);
    g.fillStyle = "#777"; g.font = "10px sans-serif";
    if (!pts.length) { g.fillText(empty || "no data yet", 6, 14); return; }
    const tmax = Math.max(view.end, ...pts.map((p) => p[0]), 1);
    const ymax = Math.max(...pts.map((p) => p[1]), 1);
    g.fillText(`${ymax.toFixed(0)}`, 2, 10); g.fillText(`t=${tmax.toFixed(0)}`, cv.width - 40, cv.height - 3);
    g.strokeStyle = "#1e88e5"; g.lineWidth = 1.5; g.beginPath();
    pts.forEach(([t, y], i) => {
      const px = 4 + (t / tmax) * (cv.width - 8), py = cv.height - 4 - (y / ymax) * (cv.height - 16);
      if (i) g.lineTo(px, py); else g.moveTo(px, py);
    });
    g.stroke();
    if (view.mode === "report") {
      const px = 4 + ((view.counts.t || 0) / tmax) * (cv.width - 8);
      g.strokeStyle = "#d81b60"; g.beginPath(); g.moveTo(px, 0); g.lineTo(px, cv.height); g.stroke();
    }
  }

  function detail(m) {
    if (m.id !== view.selected) return;
    $("robot-detail").hidden = false;
    $("robot-id").textContent = m.id;
    $("robot-status").textContent = m.alive ? m.status : "dead";
    const list = (id, items) => {
      const ul = $(id); ul.replaceChildren();
      for (const it of items.length ? items : ["(none)"]) {
        const li = document.createElement("li"); li.textContent = it; ul.appendChild(li);
      }
    };
    list("bundle", m.bundle); list("final", m.final); list("carrying", m.carrying);
    $("robot-dropped").textContent = m.dropped ? `its messages heard: ${m.heard}; messages to `
      + `it dropped: ${m.dropped[0]} lost, ${m.dropped[1]} by a partition, ${m.dropped[2]} out `
      + "of range" : "";
    list("messages-list", m.messages.map(([t, type, text]) =>
      (t === null ? "" : `t=${t.toFixed(1)} `) + `${type}: ${text}`));
    const table = $("winners"); table.replaceChildren();
    for (const [label, w] of m.winners) {
      const tr = table.insertRow(); tr.insertCell().textContent = label;
      tr.insertCell().textContent = `robot ${w}`;
    }
    $("winners-total").textContent = `(${m.winners_total} items)`;
  }

  function cellAt(ev) {
    const b = canvas.getBoundingClientRect();
    return [(ev.clientX - b.left) / cell, (ev.clientY - b.top) / cell];
  }
  function robotAt(cx, cy) {
    let best = null, bestD = 2.5;
    for (const r of view.scene.robots) {
      const row = view.robots[r.id];
      if (!row) continue;
      const d = Math.hypot(row[0] + r.size / 2 - cx, row[1] + r.size / 2 - cy);
      if (d < bestD) { best = r.id; bestD = d; }
    }
    return best;
  }
  canvas.addEventListener("click", (ev) => {
    if (!view.scene) return;
    const [cx, cy] = cellAt(ev);
    const id = robotAt(cx, cy);
    view.selected = id; view.dirty = true;
    if (id === null) { $("robot-detail").hidden = true; return; }
    send({robot: id});
  });
  setInterval(() => { if (view.selected !== null) send({robot: view.selected}); }, 1000);
  canvas.addEventListener("mousemove", (ev) => {
    if (!view.scene) return;
    const [cx, cy] = cellAt(ev);
    const tip = $("tip"), lines = [];
    const id = robotAt(cx, cy);
    if (id !== null) lines.push(`robot ${id}: ${view.robots[id][2]}`);
    const ids = window.gcbhaView.pieceAt[`${Math.floor(cx)},${Math.floor(cy)}`] || [];
    const byId = Object.fromEntries(view.scene.pieces.map((p) => [p.id, p]));
    for (const j of ids.slice(0, 6)) {
      lines.push(`piece ${j} (order ${byId[j].order}): ${view.pieces[j][0]}: ${view.pieces[j][1]}`);
    }
    if (!lines.length) { tip.hidden = true; return; }
    tip.textContent = lines.join("\n"); tip.style.whiteSpace = "pre-line";
    tip.style.left = `${ev.offsetX + 12}px`; tip.style.top = `${ev.offsetY + 12}px`;
    tip.hidden = false;
  });
  canvas.addEventListener("mouseleave", () => { $("tip").hidden = true; });

  $("pause").addEventListener("click", () => send({pause: $("pause").textContent === "pause"}));
  $("speed").addEventListener("change", () => {
    const v = $("speed").value; send({speed: v === "max" ? "max" : Number(v)});
  });
  let seekPending = false;
  $("slider").addEventListener("input", () => {
    if (seekPending) return;
    seekPending = true;
    requestAnimationFrame(() => { seekPending = false; send({seek: Number($("slider").value)}); });
  });
  let playing = null;
  $("play").addEventListener("click", () => {
    if (playing) { clearInterval(playing); playing = null; $("play").textContent = "play"; return; }
    $("play").textContent = "pause";
    playing = setInterval(() => {
      const t = Math.min(view.end, Number($("slider").value) + view.end / 200);
      $("slider").value = String(t); send({seek: t});
      if (t >= view.end) { clearInterval(playing); playing = null; $("play").textContent = "play"; }
    }, 100);
  });
  addEventListener("resize", () => { if (view.scene) layout(); });
  connect();
  requestAnimationFrame(draw);
})();
