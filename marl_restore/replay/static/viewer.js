/* marl_restore replay viewer: plain JS on canvas, no dependencies, works offline.
 *
 * The episode arrives as compact arrays in <script id="viewer-data"> (built by
 * marl_restore/replay/viewer_data.py): times in integer micro-hours, coordinates in metres,
 * delta-encoded where monotone. Every state at time T is "the last entry at or before T", as
 * `marl-restore replay FILE --at t` computes it; this file only indexes and draws.
 */
(function () {
  "use strict";

  const D = JSON.parse(document.getElementById("viewer-data").textContent);
  const G = D.feeder, US = D.us_per_h, STATUSES = D.statuses, SCOL = D.status_colors;
  const C = { lit: "#2a9d3a", dark: "#3a3a3a", road: "#c9c9c9", local: "#e0e0e0", closed: "#d62728",
              known: "#d62728", unknown: "#8a8a8a", repaired: "#2a9d3a", ticket: "#ff8c00", depot: "#7b3fa0",
              cursor: "#d62728", sel: "#ffbf00" };
  const $ = (id) => document.getElementById(id);
  const el = (tag, attrs, text) => {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  };

  // ------------------------------------------------------------------ decoding
  function undelta(a) {
    const out = new Array(a.length);
    let s = 0;
    for (let i = 0; i < a.length; i++) { s += a[i]; out[i] = s; }
    return out;
  }
  /** Index of the last element <= x in a sorted array, or -1. */
  function lastLE(arr, x) {
    let lo = 0, hi = arr.length - 1, r = -1;
    while (lo <= hi) {
      const m = (lo + hi) >> 1;
      if (arr[m] <= x) { r = m; lo = m + 1; } else hi = m - 1;
    }
    return r;
  }
  const points = (flat) => { const o = []; for (let i = 0; i < flat.length; i += 2) o.push([flat[i] / 1000, flat[i + 1] / 1000]); return o; };
  const pairs = (flat) => { const o = []; for (let i = 0; i < flat.length; i += 2) o.push([flat[i], flat[i + 1]]); return o; };

  const busXY = points(G.bus_xy), compXY = points(G.comp_xy), roadXY = points(G.road_xy), depotXY = points(G.depot_xy);
  const branches = pairs(G.branches), roadEdges = pairs(G.road_edges);
  const switchXY = G.switch_branch.map((b) => {
    const [i, j] = branches[b];
    return [(busXY[i][0] + busXY[j][0]) / 2, (busXY[i][1] + busXY[j][1]) / 2];
  });
  const bounds = (() => {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (const [x, y] of roadXY.concat(busXY, depotXY)) {
      x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
    }
    return { x0, y0, x1, y1 };
  })();

  function decodePane(P, i) {
    const p = { i, P, id: "p" + i, S: P.strings, sel: { crew: null, dec: null }, listKey: null };
    p.stT = undelta(P.st_t);
    p.stKw = undelta(P.st_kw).map((v) => v / 100);
    const nb = busXY.length;
    p.busOn = new Array(p.stT.length);
    let cur = new Uint8Array(nb).fill(1), ci = 0;
    for (let s = 0; s < p.stT.length; s++) {
      if (ci < P.bus_changes.length && P.bus_changes[ci][0] === s) {
        cur = cur.slice();
        const ch = P.bus_changes[ci];
        for (let j = 1; j < ch.length; j++) cur[ch[j]] ^= 1;
        ci++;
      }
      p.busOn[s] = cur;
    }
    p.damage = P.damage.map(([c, tk, tr]) => ({ c, tk, tr }));
    p.crews = P.crews.map((c) => ({ ivT: undelta(c.iv_t), ivS: c.iv_s, kt: undelta(c.kt),
                                    kx: undelta(c.kx).map((v) => v / 1000), ky: undelta(c.ky).map((v) => v / 1000) }));
    const d = Object.assign({}, P.decisions);
    d.t = undelta(d.t);
    p.dec = d;
    p.nDec = d.t.length;
    p.decOfCrew = p.crews.map(() => []);
    p.decTOfCrew = p.crews.map(() => []);
    for (let j = 0; j < p.nDec; j++) { p.decOfCrew[d.crew[j]].push(j); p.decTOfCrew[d.crew[j]].push(d.t[j]); }
    return p;
  }
  const panes = D.panes.map(decodePane);
  const tEnd = Math.max(...panes.map((p) => p.P.t_end), 1);
  const maxMW = Math.max(...panes.map((p) => p.P.total_kw)) / 1000;

  // ------------------------------------------------------------------ state at T
  function paneState(p, T) {
    const si = lastLE(p.stT, T);
    const served = si >= 0 ? p.stKw[si] : NaN;
    const crews = p.crews.map((c) => { const j = lastLE(c.ivT, T); return j >= 0 ? STATUSES[c.ivS[j]] : "off"; });
    let known = 0, unknown = 0, repaired = 0;
    for (const d of p.damage) {
      if (d.tr >= 0 && d.tr <= T) repaired++;
      else if (d.tk >= 0 && d.tk <= T) known++;
      else unknown++;
    }
    const closed = new Uint8Array(roadEdges.length);
    for (const e of p.P.roads_closed0) closed[e] = 1;
    for (const [t, e, c] of p.P.roads) { if (t > T) break; closed[e] = c; }
    const swClosed = G.switch_closed0.slice();
    for (const [t, s, c] of p.P.switches) { if (t > T) break; swClosed[s] = c; }
    return { si, served, share: served / p.P.total_kw, crews, known, unknown, repaired, closed, swClosed,
             busOn: si >= 0 ? p.busOn[si] : p.busOn[0] };
  }
  function crewPos(c, T) {
    const j = lastLE(c.kt, T);
    if (j < 0) return [c.kx[0], c.ky[0], 0];
    if (j + 1 >= c.kt.length) return [c.kx[j], c.ky[j], j];
    const w = (T - c.kt[j]) / (c.kt[j + 1] - c.kt[j]);
    return [c.kx[j] + w * (c.kx[j + 1] - c.kx[j]), c.ky[j] + w * (c.ky[j + 1] - c.ky[j]), j];
  }
  /** Keyframe positions still ahead on the current drive (up to where the crew next stands still). */
  function routeAhead(c, j) {
    const out = [];
    for (let k = j + 1; k < c.kt.length; k++) {
      out.push([c.kx[k], c.ky[k]]);
      if (k + 1 < c.kt.length && c.kx[k + 1] === c.kx[k] && c.ky[k + 1] === c.ky[k]) break;
    }
    return out;
  }
  const latestDecisionOf = (p, k, T) => { const j = lastLE(p.decTOfCrew[k], T); return j >= 0 ? p.decOfCrew[k][j] : null; };

  // ------------------------------------------------------------------ formatting
  const fmtH = (us) => (us / US).toFixed(2) + " h";
  /** "+1 d 06:24": days, hours and minutes since the start of the episode. */
  function fmtClock(us) {
    const h = us / US, d = Math.floor(h / 24), m = Math.floor((h - 24 * d) * 60 + 1e-9);
    return "+" + d + " d " + String(Math.floor(m / 60)).padStart(2, "0") + ":" + String(m % 60).padStart(2, "0");
  }
  const str = (p, i) => (i === undefined || i === null || i < 0 ? "" : p.S[i]);

  // ------------------------------------------------------------------ layout
  let T = 0, playing = false, speed = 1, lastTs = null;
  const slider = $("time-slider"), timeInput = $("time-input"), label = $("time-label");
  slider.max = String(tEnd);
  timeInput.max = (tEnd / US).toFixed(2);

  function buildLegend() {
    const lg = $("legend");
    for (const s of STATUSES) {
      const span = el("span", {}, "");
      const sw = el("span", { class: "sw", style: "background:" + SCOL[s] + ";border-radius:50%" });
      span.append(sw, document.createTextNode(s));
      lg.append(span);
    }
    const items = [["energized", C.lit], ["de-energized", C.dark], ["closed road", C.closed],
                   ["damage known", C.known], ["unknown (hidden)", C.unknown], ["repaired", C.repaired],
                   ["new ticket", C.ticket], ["depot", C.depot]];
    for (const [name, col] of items) {
      const span = el("span");
      span.append(el("span", { class: "sw", style: "background:" + col }), document.createTextNode(name));
      lg.append(span);
    }
    lg.append(el("span", {}, "◆ critical load · ■/□ switch closed/open · ▲ source"));
  }

  function buildPane(p) {
    const P = p.P, id = p.id, s = P.summary;
    const sec = el("section", { class: "pane", id });
    sec.append(el("h2", {}, P.label + (P.file ? "  (" + P.file + ")" : "")));
    const m = [];
    if (s.ens_mwh !== undefined) m.push("ENS " + s.ens_mwh.toFixed(2) + " MWh");
    if (s.crit_t95_min !== undefined) m.push("critical t95 " + s.crit_t95_min.toFixed(0) + " min");
    if (s.travel_km !== undefined) m.push("travel " + s.travel_km.toFixed(1) + " km");
    if (s.decisions !== undefined) m.push(s.decisions + " decisions");
    if (s.repairs !== undefined) m.push(s.repairs + " repairs");
    m.push("K=" + P.n_crews, P.family + " seed " + P.seed);
    sec.append(el("div", { class: "metrics" }, m.join(" · ")));
    const row = el("div", { class: "row" });
    const wrap = el("div", { class: "map-wrap" });
    wrap.append(el("canvas", { id: id + "-map", "aria-label": "map" }));
    const side = el("div", { class: "side" });
    const r1 = el("div", { class: "readout" });
    r1.append("energized ", el("b", { id: id + "-energized", "data-share": "" }), " · served ",
              el("b", { id: id + "-served" }), " of " + P.total_kw.toFixed(0) + " kW");
    side.append(r1, el("div", { class: "readout", id: id + "-damage" }), el("div", { class: "readout", id: id + "-roads" }));
    side.append(el("div", { class: "section-title" }, "Crews (click to follow)"));
    const tbl = el("table", { class: "crews", id: id + "-crews" });
    p.crews.forEach((c, k) => {
      const tr = el("tr", { id: id + "-crew-" + k, "data-crew": "crew_" + k, "data-status": "" });
      const sw = el("td", { class: "sw" });
      sw.append(el("span"));
      tr.append(sw, el("td", {}, "crew_" + k), el("td", { class: "st" }), el("td", { class: "task muted" }));
      tr.addEventListener("click", () => selectCrew(p, k));
      tbl.append(tr);
    });
    side.append(tbl);
    row.append(wrap, side);
    sec.append(row);
    sec.append(el("div", { class: "section-title" }, "Served load (MW)"));
    sec.append(el("canvas", { id: id + "-served-chart", "aria-label": "served load" }));
    sec.append(el("div", { class: "section-title" }, "Crews over time (click a tick for its decision)"));
    sec.append(el("canvas", { id: id + "-gantt", "aria-label": "Gantt chart" }));
    const dt = el("div", { class: "section-title" });
    dt.append("Decisions near t ", el("span", { id: id + "-declist-scope", class: "muted" }));
    sec.append(dt);
    const dl = el("div", { class: "declist" });
    dl.append(el("table", { id: id + "-declist" }));
    sec.append(dl);
    sec.append(el("div", { class: "section-title" }, "Decision record"));
    sec.append(el("div", { class: "record", id: id + "-record" }, "Click a crew, a decision or a Gantt tick."));
    $("panes").append(sec);
    p.map = $(id + "-map"); p.chart = $(id + "-served-chart"); p.gantt = $(id + "-gantt");
    p.map.addEventListener("click", (ev) => onMapClick(p, ev));
    p.map.addEventListener("mousemove", (ev) => onMapHover(p, ev));
    p.map.addEventListener("mouseleave", () => { $("tooltip").hidden = true; });
    for (const cv of [p.chart, p.gantt]) {
      cv.addEventListener("mousedown", (ev) => onTimeCanvas(p, cv, ev, true));
      cv.addEventListener("mousemove", (ev) => { if (ev.buttons & 1) onTimeCanvas(p, cv, ev, false); });
    }
  }

  const DPR = () => window.devicePixelRatio || 1;
  function sizeCanvas(cv, w, h) {
    const r = DPR();
    cv.width = Math.round(w * r); cv.height = Math.round(h * r);
    cv.style.height = h + "px";
    const ctx = cv.getContext("2d");
    ctx.setTransform(r, 0, 0, r, 0, 0);
    return ctx;
  }
  const GL = 52, GR = 8, LANE = 14, AXIS = 16;
  function layout() {
    for (const p of panes) {
      const w = p.map.parentElement.clientWidth || 600;
      const dx = bounds.x1 - bounds.x0, dy = bounds.y1 - bounds.y0, pad = 14;
      const h = Math.max(240, Math.min(720, Math.round((w - 2 * pad) * dy / dx + 2 * pad)));
      sizeCanvas(p.map, w, h);
      const s = Math.min((w - 2 * pad) / dx, (h - 2 * pad) / dy);
      const ox = (w - s * dx) / 2, oy = (h - s * dy) / 2;
      p.tx = (x) => ox + (x - bounds.x0) * s;
      p.ty = (y) => h - oy - (y - bounds.y0) * s;
      p.mapW = w; p.mapH = h;
      const cw = p.chart.parentElement.clientWidth || 600;
      p.chartW = cw; p.chartH = 110;
      sizeCanvas(p.chart, cw, p.chartH);
      p.ganttW = cw; p.ganttH = p.crews.length * LANE + AXIS + 4;
      sizeCanvas(p.gantt, cw, p.ganttH);
      p.gx = (t) => GL + (t / tEnd) * (p.ganttW - GL - GR);
      p.gt = (x) => Math.max(0, Math.min(tEnd, Math.round(((x - GL) / (p.ganttW - GL - GR)) * tEnd)));
      p.chartStatic = drawChartStatic(p);
      p.ganttStatic = drawGanttStatic(p);
    }
  }

  // ------------------------------------------------------------------ map
  function drawMap(p, st) {
    const ctx = p.map.getContext("2d"), X = p.tx, Y = p.ty;
    ctx.clearRect(0, 0, p.mapW, p.mapH);
    ctx.lineCap = "round";
    const stroke = (color, width, dash, build) => {
      ctx.beginPath(); build(); ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash); ctx.stroke();
    };
    const seg = (a, b) => { ctx.moveTo(X(a[0]), Y(a[1])); ctx.lineTo(X(b[0]), Y(b[1])); };
    stroke(C.local, 1, [], () => roadEdges.forEach(([a, b], e) => { if (!st.closed[e] && G.road_class[e] !== 0) seg(roadXY[a], roadXY[b]); }));
    stroke(C.road, 1.8, [], () => roadEdges.forEach(([a, b], e) => { if (!st.closed[e] && G.road_class[e] === 0) seg(roadXY[a], roadXY[b]); }));
    stroke(C.closed, 1.8, [4, 3], () => roadEdges.forEach(([a, b], e) => { if (st.closed[e]) seg(roadXY[a], roadXY[b]); }));
    const lit = (br) => st.busOn[br[0]] && st.busOn[br[1]];
    stroke(C.dark, 2.6, [], () => branches.forEach((br) => { if (!lit(br)) seg(busXY[br[0]], busXY[br[1]]); }));
    stroke(C.lit, 2.6, [], () => branches.forEach((br) => { if (lit(br)) seg(busXY[br[0]], busXY[br[1]]); }));
    ctx.setLineDash([]);
    switchXY.forEach(([x, y], s) => {
      ctx.fillStyle = st.swClosed[s] ? C.dark : "#fff"; ctx.strokeStyle = C.dark; ctx.lineWidth = 1.2;
      ctx.fillRect(X(x) - 3.5, Y(y) - 3.5, 7, 7); ctx.strokeRect(X(x) - 3.5, Y(y) - 3.5, 7, 7);
    });
    const [sx, sy] = busXY[G.source];
    ctx.fillStyle = "#000"; ctx.beginPath();
    ctx.moveTo(X(sx), Y(sy) - 7); ctx.lineTo(X(sx) - 6, Y(sy) + 5); ctx.lineTo(X(sx) + 6, Y(sy) + 5); ctx.fill();
    ctx.font = "10px system-ui, sans-serif"; ctx.textBaseline = "middle";
    depotXY.forEach(([x, y], d) => {
      ctx.fillStyle = C.depot; ctx.fillRect(X(x) - 5, Y(y) - 5, 10, 10);
      ctx.fillText(G.depot_names[d], X(x) + 7, Y(y));
    });
    for (const [b, name, facility] of G.critical) {
      const x = X(busXY[b][0]), y = Y(busXY[b][1]);
      ctx.beginPath(); ctx.moveTo(x, y - 6); ctx.lineTo(x + 6, y); ctx.lineTo(x, y + 6); ctx.lineTo(x - 6, y); ctx.closePath();
      ctx.fillStyle = st.busOn[b] ? C.lit : C.closed; ctx.fill(); ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.stroke();
      ctx.fillStyle = "#333"; ctx.fillText(facility || name, x + 8, y);
    }
    for (const d of p.damage) {
      const x = X(compXY[d.c][0]), y = Y(compXY[d.c][1]);
      if (d.tr >= 0 && d.tr <= T) {
        ctx.strokeStyle = C.repaired; ctx.lineWidth = 1.5; ctx.beginPath(); ctx.arc(x, y, 3, 0, 2 * Math.PI); ctx.stroke();
        continue;
      }
      const known = d.tk >= 0 && d.tk <= T, r = known ? 4 : 3;
      ctx.strokeStyle = known ? C.known : C.unknown; ctx.lineWidth = known ? 2.2 : 1.2;
      ctx.beginPath(); ctx.moveTo(x - r, y - r); ctx.lineTo(x + r, y + r); ctx.moveTo(x - r, y + r); ctx.lineTo(x + r, y - r); ctx.stroke();
      if (known && d.tk > 0 && T - d.tk < US) {
        ctx.strokeStyle = C.ticket; ctx.lineWidth = 1.5; ctx.beginPath(); ctx.arc(x, y, 8, 0, 2 * Math.PI); ctx.stroke();
      }
    }
    p.crewXY = [];
    p.crews.forEach((c, k) => {
      const [x, y, j] = crewPos(c, T), status = st.crews[k];
      if (status === "travel") {
        const ahead = routeAhead(c, j);
        if (ahead.length) {
          ctx.beginPath(); ctx.moveTo(X(x), Y(y));
          for (const q of ahead) ctx.lineTo(X(q[0]), Y(q[1]));
          ctx.strokeStyle = SCOL[status]; ctx.lineWidth = 1.5; ctx.setLineDash([3, 3]); ctx.stroke(); ctx.setLineDash([]);
        }
      }
      p.crewXY.push([X(x), Y(y)]);
    });
    fanOut(p.crewXY);
    ctx.font = "bold 9px system-ui, sans-serif"; ctx.textAlign = "center";
    p.crews.forEach((c, k) => {
      const [x, y] = p.crewXY[k];
      if (p.sel.crew === k) { ctx.beginPath(); ctx.arc(x, y, 11, 0, 2 * Math.PI); ctx.fillStyle = C.sel; ctx.fill(); }
      ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI);
      ctx.fillStyle = SCOL[st.crews[k]]; ctx.fill(); ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.stroke();
      ctx.fillStyle = "#fff"; ctx.fillText(String(k), x, y + 0.5);
    });
    ctx.textAlign = "start";
  }
  /** Spread markers that sit on one spot (a depot, a shared job) around it, so each stays visible. */
  function fanOut(xy) {
    const groups = new Map();
    xy.forEach(([x, y], k) => {
      const key = Math.round(x / 5) + ":" + Math.round(y / 5);
      if (!groups.has(key)) groups.set(key, []);
      groups.get(key).push(k);
    });
    for (const members of groups.values()) {
      if (members.length < 2) continue;
      const r = 6 + 1.5 * members.length;
      members.forEach((k, j) => {
        const a = (2 * Math.PI * j) / members.length - Math.PI / 2;
        xy[k] = [xy[k][0] + r * Math.cos(a), xy[k][1] + r * Math.sin(a)];
      });
    }
  }
  function canvasXY(cv, ev) { const r = cv.getBoundingClientRect(); return [ev.clientX - r.left, ev.clientY - r.top]; }
  function nearestCrew(p, mx, my, radius) {
    let best = null, bd = radius * radius;
    (p.crewXY || []).forEach(([x, y], k) => { const d = (x - mx) ** 2 + (y - my) ** 2; if (d <= bd) { bd = d; best = k; } });
    return best;
  }
  function onMapClick(p, ev) {
    const [mx, my] = canvasXY(p.map, ev);
    const k = nearestCrew(p, mx, my, 12);
    if (k !== null) selectCrew(p, k);
  }
  function onMapHover(p, ev) {
    const [mx, my] = canvasXY(p.map, ev), tip = $("tooltip");
    let text = null;
    const k = nearestCrew(p, mx, my, 10);
    if (k !== null) {
      const j = latestDecisionOf(p, k, T);
      text = "crew_" + k + " · " + paneState(p, T).crews[k] + (j !== null ? " · last: " + str(p, p.dec.m[j]) : "");
    } else {
      let bd = 49;
      for (const d of p.damage) {
        const dd = (p.tx(compXY[d.c][0]) - mx) ** 2 + (p.ty(compXY[d.c][1]) - my) ** 2;
        if (dd < bd) {
          bd = dd;
          const state = d.tr >= 0 && d.tr <= T ? "repaired at " + fmtH(d.tr)
            : d.tk >= 0 && d.tk <= T ? "known since " + fmtH(d.tk) : "damaged, not yet reported";
          text = G.comp_names[d.c] + " · " + state;
        }
      }
    }
    if (text === null) { tip.hidden = true; return; }
    tip.textContent = text; tip.hidden = false;
    tip.style.left = ev.clientX + 12 + "px"; tip.style.top = ev.clientY + 12 + "px";
  }

  // ------------------------------------------------------------------ served chart and Gantt
  function timeTicks(ctx, x, top, bottom, w) {
    const step = tEnd > 72 * US ? 24 * US : tEnd > 24 * US ? 6 * US : 2 * US;
    ctx.strokeStyle = "#eee"; ctx.fillStyle = "#666"; ctx.font = "10px system-ui, sans-serif"; ctx.lineWidth = 1;
    ctx.textBaseline = "top"; ctx.textAlign = "center";
    for (let t = 0; t <= tEnd; t += step) {
      const xx = x(t);
      ctx.beginPath(); ctx.moveTo(xx, top); ctx.lineTo(xx, bottom); ctx.stroke();
      ctx.fillText((t / US).toFixed(0) + " h", Math.min(Math.max(xx, 14), w - 14), bottom + 2);
    }
    ctx.textAlign = "start"; ctx.textBaseline = "middle";
  }
  function offscreen(w, h) {
    const cv = document.createElement("canvas");
    const ctx = sizeCanvas(cv, w, h);
    return [cv, ctx];
  }
  function drawChartStatic(p) {
    const w = p.chartW, h = p.chartH, top = 6, bottom = h - AXIS;
    const [cv, ctx] = offscreen(w, h);
    const y = (mw) => bottom - (mw / maxMW) * (bottom - top);
    p.cy = y;
    timeTicks(ctx, p.gx, top, bottom, w);
    ctx.fillStyle = "#666"; ctx.font = "10px system-ui, sans-serif";
    ctx.fillText(maxMW.toFixed(1), 4, y(maxMW) + 4); ctx.fillText("0", 4, bottom - 4);
    const curve = (q, color, width, dash) => {
      ctx.beginPath();
      for (let s = 0; s < q.stT.length; s++) {
        const x0 = p.gx(q.stT[s]), x1 = p.gx(s + 1 < q.stT.length ? q.stT[s + 1] : q.P.t_end), yy = y(q.stKw[s] / 1000);
        if (s === 0) ctx.moveTo(x0, yy); else ctx.lineTo(x0, yy);
        ctx.lineTo(x1, yy);
      }
      ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash); ctx.stroke(); ctx.setLineDash([]);
    };
    ctx.beginPath(); ctx.moveTo(p.gx(0), y(p.P.total_kw / 1000)); ctx.lineTo(p.gx(tEnd), y(p.P.total_kw / 1000));
    ctx.strokeStyle = "#000"; ctx.lineWidth = 0.8; ctx.setLineDash([4, 3]); ctx.stroke(); ctx.setLineDash([]);
    for (const q of panes) if (q !== p) curve(q, "#999", 1.2, [3, 2]);
    curve(p, C.lit, 1.8, []);
    return cv;
  }
  function drawGanttStatic(p) {
    const w = p.ganttW, h = p.ganttH, bottom = p.crews.length * LANE + 2;
    const [cv, ctx] = offscreen(w, h);
    timeTicks(ctx, p.gx, 0, bottom, w);
    ctx.font = "10px system-ui, sans-serif"; ctx.fillStyle = "#333";
    p.crews.forEach((c, k) => {
      const y0 = 1 + k * LANE;
      ctx.fillStyle = "#333"; ctx.fillText("crew_" + k, 2, y0 + LANE / 2);
      for (let j = 0; j < c.ivT.length; j++) {
        const t0 = c.ivT[j], t1 = j + 1 < c.ivT.length ? c.ivT[j + 1] : p.P.t_end;
        if (t1 <= t0) continue;
        ctx.fillStyle = SCOL[STATUSES[c.ivS[j]]];
        ctx.fillRect(p.gx(t0), y0 + 2, Math.max(0.6, p.gx(t1) - p.gx(t0)), LANE - 4);
      }
      ctx.fillStyle = "#000";
      for (const t of p.decTOfCrew[k]) ctx.fillRect(Math.round(p.gx(t)), y0, 1, 4);
    });
    return cv;
  }
  function drawTimeCanvas(p, cv, stat, w, h, bottom, extra) {
    const ctx = cv.getContext("2d");
    ctx.clearRect(0, 0, w, h);
    ctx.drawImage(stat, 0, 0, w, h);
    extra(ctx);
    const x = p.gx(T);
    ctx.strokeStyle = C.cursor; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, bottom); ctx.stroke();
  }
  function drawChart(p, st) {
    drawTimeCanvas(p, p.chart, p.chartStatic, p.chartW, p.chartH, p.chartH - AXIS, (ctx) => {
      if (!isFinite(st.served)) return;
      const x = p.gx(T), y = p.cy(st.served / 1000);
      ctx.fillStyle = C.lit; ctx.beginPath(); ctx.arc(x, y, 3.5, 0, 2 * Math.PI); ctx.fill();
      ctx.fillStyle = "#222"; ctx.font = "10px system-ui, sans-serif";
      const txt = (st.served / 1000).toFixed(2) + " MW";
      ctx.fillText(txt, x + 6 + 60 > p.chartW ? x - 66 : x + 6, Math.max(10, y - 8));
    });
  }
  function drawGantt(p) {
    drawTimeCanvas(p, p.gantt, p.ganttStatic, p.ganttW, p.ganttH, p.crews.length * LANE + 2, (ctx) => {
      if (p.sel.crew !== null) {
        ctx.strokeStyle = C.sel; ctx.lineWidth = 2; ctx.strokeRect(GL - 1, 1 + p.sel.crew * LANE, p.ganttW - GL - GR + 2, LANE);
      }
      if (p.sel.dec !== null) {
        const x = p.gx(p.dec.t[p.sel.dec]), y = 1 + p.dec.crew[p.sel.dec] * LANE;
        ctx.fillStyle = C.sel; ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
        ctx.beginPath(); ctx.moveTo(x, y + 6); ctx.lineTo(x - 5, y - 1); ctx.lineTo(x + 5, y - 1); ctx.closePath(); ctx.fill(); ctx.stroke();
      }
    });
  }
  function onTimeCanvas(p, cv, ev, click) {
    const [mx, my] = canvasXY(cv, ev);
    if (cv === p.gantt && click) {
      const k = Math.floor((my - 1) / LANE);
      if (k >= 0 && k < p.crews.length) {
        let best = null, bd = 4;
        for (const j of p.decOfCrew[k]) { const d = Math.abs(p.gx(p.dec.t[j]) - mx); if (d <= bd) { bd = d; best = j; } }
        if (best !== null) { selectDecision(p, best, true); return; }
      }
    }
    seek(p.gt(mx));
  }

  // ------------------------------------------------------------------ side panel, decisions, record
  function updateReadouts(p, st) {
    const id = p.id, en = $(id + "-energized");
    en.dataset.share = String(st.share);
    en.textContent = (100 * st.share).toFixed(1) + " %";
    $(id + "-served").textContent = st.served.toFixed(0);
    const dm = $(id + "-damage");
    dm.dataset.known = st.known; dm.dataset.unknown = st.unknown; dm.dataset.repaired = st.repaired;
    dm.textContent = "damage: " + st.known + " known, " + st.unknown + " not yet reported, " + st.repaired + " repaired";
    let nClosed = 0;
    for (const c of st.closed) nClosed += c;
    const rd = $(id + "-roads");
    rd.dataset.closed = nClosed;
    rd.textContent = "closed road segments: " + nClosed + " of " + roadEdges.length;
    p.crews.forEach((c, k) => {
      const tr = $(id + "-crew-" + k), s = st.crews[k];
      if (tr.dataset.status !== s) {
        tr.dataset.status = s;
        tr.querySelector("td.sw span").style.background = SCOL[s];
        tr.querySelector("td.st").textContent = s;
      }
      const j = latestDecisionOf(p, k, T);
      const task = j !== null && s !== "off" && s !== "idle" && s !== "break" ? str(p, p.dec.m[j]) : "";
      const td = tr.querySelector("td.task");
      if (td.textContent !== task) td.textContent = task;
      tr.classList.toggle("sel", p.sel.crew === k);
    });
  }
  function updateDecisionList(p) {
    const crew = p.sel.crew;
    const idx = crew === null ? null : p.decOfCrew[crew];
    const times = crew === null ? p.dec.t : p.decTOfCrew[crew];
    const j = lastLE(times, T);
    const key = crew + ":" + j + ":" + p.sel.dec;
    if (key === p.listKey) return;
    p.listKey = key;
    $(p.id + "-declist-scope").textContent = crew === null ? "(all crews)" : "(crew_" + crew + ")";
    const tbl = $(p.id + "-declist");
    tbl.textContent = "";
    const lo = Math.max(0, j - 5), hi = Math.min(times.length, j + 7);
    for (let r = lo; r < hi; r++) {
      const i = idx === null ? r : idx[r], d = p.dec;
      const tr = el("tr", { id: p.id + "-dec-" + i, "data-index": i });
      if (r === j) tr.classList.add("now");
      if (p.sel.dec === i) tr.classList.add("sel");
      let top = "";
      if (d.top && d.top[i]) {
        const tk = d.top[i];
        let pc = null;
        for (let k = 0; k < tk.length; k += 3) if (tk[k] === d.a[i]) pc = tk[k + 1] / 1e6;
        top = pc === null ? " · p < " + (tk[tk.length - 2] / 1e6).toFixed(2) : " · p=" + pc.toFixed(2);
      }
      const diff = d.ag && d.ag[i] === 0 ? "≠ greedy" : "";
      tr.append(el("td", { class: "t" }, fmtH(d.t[i])), el("td", {}, "crew_" + d.crew[i]),
                el("td", {}, str(p, d.m[i]) + top), el("td", { class: "diff" }, diff));
      tr.addEventListener("click", () => selectDecision(p, i, true));
      tbl.append(tr);
    }
    if (!times.length) tbl.append(el("tr", {}, "no decisions"));
  }
  function renderRecord(p, i) {
    const box = $(p.id + "-record"), d = p.dec, id = p.id;
    box.textContent = "";
    if (i === null) {
      box.removeAttribute("data-index");
      box.append(p.sel.crew === null ? "Click a crew, a decision or a Gantt tick."
        : "crew_" + p.sel.crew + " has made no decision yet at this time.");
      return;
    }
    box.dataset.index = i; box.dataset.crew = "crew_" + d.crew[i]; box.dataset.tUs = d.t[i];
    const head = el("div");
    const rem = d.rem[i] === null ? "" : " · " + (d.rem[i] / 100).toFixed(2) + " h left in shift";
    head.append(el("b", {}, "crew_" + d.crew[i]), " at ", el("b", {}, fmtH(d.t[i])), " · " + str(p, d.st[i]) + rem);
    box.append(head);
    const tbl = el("table");
    const row = (name, rid, value, attrs) => {
      const tr = el("tr");
      const td = el("td", Object.assign({ id: id + "-rec-" + rid }, attrs || {}), value);
      tr.append(el("td", { class: "muted" }, name), td);
      tbl.append(tr);
    };
    row("feasible actions", "feasible", String(d.nf[i]));
    row("chosen", "chosen", str(p, d.m[i]), { "data-action": d.a[i] });
    if (d.eta[i] >= 0) row("ETA", "eta", fmtH(d.eta[i]));
    if (d.erh && d.erh[i] !== null) row("expected repair", "repair", (d.erh[i] / 100).toFixed(2) + " h");
    if (d.mv && d.mv[i] !== null) row("restores (known damage)", "mv", (d.mv[i] / 10).toFixed(1) + " kW");
    if (d.g) {
      const same = d.ag && d.ag[i] === 1;
      row("greedy-value would", "greedy", same ? "the same (" + str(p, d.g[i]) + ")" : str(p, d.g[i]),
          { "data-agrees": same ? "1" : "0" });
    }
    row("reward since last decision", "reward", d.r[i] === null ? "" : (d.r[i] / 1e4).toFixed(4));
    if (d.val && d.val[i] !== null) row("critic value", "value", (d.val[i] / 1e4).toFixed(4), { "data-value": d.val[i] / 1e4 });
    box.append(tbl);
    const top = d.top ? d.top[i] : null;
    if (!top) {
      box.append(el("div", { class: "muted", id: id + "-rec-topk-none" }, "no action probabilities recorded (a heuristic policy)"));
      return;
    }
    box.append(el("div", { class: "section-title" }, "top-" + top.length / 3 + " action probabilities"));
    const tk = el("table", { id: id + "-rec-topk" });
    for (let k = 0; k < top.length; k += 3) {
      const prob = top[k + 1] / 1e6;
      const tr = el("tr", { "data-action": top[k], "data-prob": String(prob) });
      const bar = el("td");
      bar.append(el("span", { class: "bar", style: "width:" + Math.round(80 * prob) + "px" }));
      tr.append(el("td", {}, str(p, top[k + 2]) + (top[k] === d.a[i] ? "  ✓" : "")), bar,
                el("td", { class: "p" }, prob.toFixed(3)));
      tk.append(tr);
    }
    box.append(tk);
  }
  function selectCrew(p, k) {
    p.sel.crew = p.sel.crew === k ? null : k;
    p.sel.dec = null;
    p.listKey = null;
    redraw();
  }
  function selectDecision(p, i, jump) {
    p.sel.dec = i;
    p.listKey = null;
    if (jump) seek(p.dec.t[i]); else redraw();
  }

  // ------------------------------------------------------------------ time
  function seek(t) {
    T = Math.max(0, Math.min(tEnd, Math.round(t)));
    redraw();
  }
  function redraw() {
    if (String(slider.value) !== String(T)) slider.value = String(T);
    if (document.activeElement !== timeInput) timeInput.value = (T / US).toFixed(2);
    label.dataset.tUs = String(T);
    label.textContent = "t = " + fmtH(T) + " (" + fmtClock(T) + ")";
    for (const p of panes) {
      const st = paneState(p, T);
      drawMap(p, st);
      drawChart(p, st);
      drawGantt(p);
      updateReadouts(p, st);
      updateDecisionList(p);
      const rec = p.sel.dec !== null ? p.sel.dec : p.sel.crew !== null ? latestDecisionOf(p, p.sel.crew, T) : null;
      const box = $(p.id + "-record");
      if (rec === null || box.dataset.index !== String(rec)) renderRecord(p, rec);
    }
  }
  function stepDecision(dir) {
    let best = dir > 0 ? Infinity : -Infinity;
    for (const p of panes) {
      const j = lastLE(p.dec.t, dir > 0 ? T : T - 1);
      if (dir > 0 && j + 1 < p.nDec) best = Math.min(best, p.dec.t[j + 1]);
      if (dir < 0 && j >= 0) best = Math.max(best, p.dec.t[j]);
    }
    if (isFinite(best)) seek(best);
  }
  function setPlaying(on) {
    playing = on;
    $("play").innerHTML = on ? "&#10074;&#10074; pause" : "&#9654; play";
    if (on) {
      if (T >= tEnd) seek(0);
      lastTs = null;
      requestAnimationFrame(tick);
    }
  }
  function tick(ts) {
    if (!playing) return;
    if (lastTs !== null) {
      seek(T + ((ts - lastTs) / 1000) * speed * US);
      if (T >= tEnd) { setPlaying(false); return; }
    }
    lastTs = ts;
    requestAnimationFrame(tick);
  }

  slider.addEventListener("input", () => seek(Number(slider.value)));
  timeInput.addEventListener("change", () => { const h = Number(timeInput.value); if (isFinite(h)) seek(h * US); });
  $("play").addEventListener("click", () => setPlaying(!playing));
  $("next-decision").addEventListener("click", () => stepDecision(1));
  $("prev-decision").addEventListener("click", () => stepDecision(-1));
  $("speed").addEventListener("change", (ev) => { speed = Number(ev.target.value); });
  document.addEventListener("keydown", (ev) => {
    if (ev.target === timeInput || ev.target.tagName === "SELECT") return;
    if (ev.key === " ") { ev.preventDefault(); setPlaying(!playing); }
    else if (ev.key === "ArrowRight") { ev.preventDefault(); stepDecision(1); }
    else if (ev.key === "ArrowLeft") { ev.preventDefault(); stepDecision(-1); }
  }, true);
  let resizeTimer = null;
  window.addEventListener("resize", () => { clearTimeout(resizeTimer); resizeTimer = setTimeout(() => { layout(); redraw(); }, 100); });

  document.documentElement.style.setProperty("--n", String(panes.length));
  if (panes.length > 1) document.body.classList.add("compare");
  buildLegend();
  panes.forEach(buildPane);
  layout();
  redraw();
  window.viewer = { seek: (hours) => seek(hours * US), state: (i) => paneState(panes[i || 0], T), panes };
  document.documentElement.setAttribute("data-ready", "1");
  window.viewerReadyMs = performance.now();
})();
