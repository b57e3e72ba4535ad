// SRE live map page (served at /viewer). Plain JS, no build step, no external files.
// Reads GET /v1/maps, GET /v1/maps/{id}?layers=..., GET /v1/maps/{id}/overlay (JSON) and
// /viewer/scales.json; draws one cell per pixel block, row 0 at the bottom (y up).
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const query = new URLSearchParams(location.search);
  const POLL_MS = Math.max(200, Number(query.get("interval") || 1000));
  const MAX_PX = 900;
  const DTYPES = { f4: Float32Array, f8: Float64Array, u1: Uint8Array, i1: Int8Array, u2: Uint16Array,
                   i2: Int16Array, u4: Uint32Array, i4: Int32Array };
  const state = {
    mapId: query.get("map") || "", layer: query.get("layer") || "cost", yaw: query.get("yaw") || "share",
    token: sessionStorage.getItem("sre-token") || "", summaryKey: null, summary: null, data: null,
    overlay: null, scales: {}, ticks: 0, renders: 0, k: 1, dirty: true,
  };

  function headers() {
    const h = { Accept: "application/json" };
    if (state.token) h.Authorization = "Bearer " + state.token;
    return h;
  }

  async function getJSON(path) {
    const r = await fetch(path, { headers: headers(), cache: "no-store" });
    let body = null;
    try { body = await r.json(); } catch (e) { body = null; }
    if (!r.ok) {
      const err = body && body.error;
      if (r.status === 401) throw new Error("this server needs a token (field above)");
      throw new Error(err ? `${r.status} ${err.code}: ${err.message}` : `HTTP ${r.status} for ${path}`);
    }
    return body;
  }

  function decodeArray(a) {
    const T = DTYPES[a.dtype.slice(1)];
    if (!T || a.dtype[0] === ">") throw new Error(`unsupported dtype ${a.dtype}`);
    const bin = atob(a.data);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return { shape: a.shape, values: new T(bytes.buffer) };
  }

  function status(text, error) {
    const el = $("status");
    el.textContent = text;
    el.className = error ? "error" : "";
  }

  // ------------------------------------------------------------------ what is drawn
  function cellValues() {
    // Float64Array rows*cols of the chosen layer (yaw bin, or the share of bins for a stack); NaN unknown.
    const { arr, rows, cols } = state.data;
    const n = rows * cols;
    const out = new Float64Array(n);
    const v = arr.values;
    if (arr.shape.length === 3) {
      const bins = arr.shape[0];
      if (state.yaw === "share") {
        for (let c = 0; c < n; c++) {
          let s = 0;
          for (let b = 0; b < bins; b++) s += v[b * n + c];
          out[c] = s / bins;
        }
      } else {
        const b = Math.min(bins - 1, Math.max(0, Number(state.yaw) | 0));
        for (let c = 0; c < n; c++) out[c] = v[b * n + c];
      }
    } else {
      for (let c = 0; c < n; c++) out[c] = v[c];
    }
    if (state.layer === "mode") for (let c = 0; c < n; c++) if (out[c] === 255) out[c] = NaN;
    return out;
  }

  function valueRange(vals, scale) {
    if (scale.range) return scale.range;
    let lo = Infinity, hi = -Infinity;
    for (const x of vals) if (Number.isFinite(x)) { if (x < lo) lo = x; if (x > hi) hi = x; }
    if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
    if (hi <= lo) hi = lo + 1;
    return [lo, hi];
  }

  function colourOf(x, scale, lut, lo, hi, sc) {
    // The colour of the PNG figures: matplotlib's colour map of Normalize(lo, hi), 8-bit.
    if (Number.isNaN(x)) return sc.unknown_rgb;
    if (x === Infinity) return sc.over_rgb;
    const N = lut.length;
    if (scale.categorical) return lut[((x | 0) % N + N) % N];
    let idx = Math.floor(((x - lo) / (hi - lo)) * N);
    if (idx >= N) idx = N - 1;
    if (idx < 0) idx = 0;
    return lut[idx];
  }

  function render() {
    const d = state.data, sc = state.scales[state.layer];
    if (!d || !sc) return;
    const scale = sc.layers[state.layer], lut = sc.colormaps[scale.cmap];
    const vals = cellValues();
    const [lo, hi] = valueRange(vals, scale);
    const { rows, cols } = d;
    const img = new ImageData(cols, rows);
    let hasUnknown = false, hasInf = false;
    for (let i = 0; i < rows; i++) {
      for (let j = 0; j < cols; j++) {
        const x = vals[i * cols + j];
        if (Number.isNaN(x)) hasUnknown = true;
        if (x === Infinity) hasInf = true;
        const rgb = colourOf(x, scale, lut, lo, hi, sc);
        const p = ((rows - 1 - i) * cols + j) * 4;          // row 0 (lowest y) at the bottom
        img.data[p] = rgb[0]; img.data[p + 1] = rgb[1]; img.data[p + 2] = rgb[2]; img.data[p + 3] = 255;
      }
    }
    const off = document.createElement("canvas");
    off.width = cols; off.height = rows;
    off.getContext("2d").putImageData(img, 0, 0);
    const avail = Math.min(MAX_PX, Math.max(200, window.innerWidth - 360), Math.max(200, window.innerHeight - 80));
    const k = Math.max(1, Math.floor(avail / Math.max(rows, cols)));
    state.k = k;
    for (const id of ["layer-canvas", "overlay-canvas"]) {
      const c = $(id);
      c.width = cols * k; c.height = rows * k;
    }
    const ctx = $("layer-canvas").getContext("2d");
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(off, 0, 0, cols * k, rows * k);
    legend(scale, lut, lo, hi, hasUnknown, hasInf, sc);
    drawOverlay();
    info();
    state.renders += 1;
  }

  function legend(scale, lut, lo, hi, hasUnknown, hasInf, sc) {
    const stack = state.data.arr.shape.length === 3;
    let unit = scale.unit;
    if (stack && state.yaw !== "share") unit = "0/1";
    const title = state.layer + (stack ? (state.yaw === "share" ? " (all headings)" : ` (heading bin ${state.yaw})`) : "");
    $("legend-title").textContent = unit ? `${title} [${unit}]` : title;
    const c = $("scale"), ctx = c.getContext("2d");
    const list = $("swatches");
    list.textContent = "";
    const swatch = (rgb, text) => {
      const li = document.createElement("li"), i = document.createElement("i");
      i.style.background = `rgb(${rgb.join(",")})`;
      li.append(i, text);
      list.append(li);
    };
    if (scale.categorical) {
      c.hidden = true;
      $("scale-min").textContent = ""; $("scale-max").textContent = "";
      modeNames().forEach((m, k) => swatch(lut[k % lut.length], `${k}: ${m}`));
    } else {
      c.hidden = false;
      for (let x = 0; x < c.width; x++) {
        const rgb = lut[Math.min(lut.length - 1, Math.floor((x / c.width) * lut.length))];
        ctx.fillStyle = `rgb(${rgb.join(",")})`;
        ctx.fillRect(x, 0, 1, c.height);
      }
      $("scale-min").textContent = fmt(lo);
      $("scale-max").textContent = fmt(hi);
    }
    if (hasUnknown) swatch(sc.unknown_rgb, "unknown (not seen)");
    if (hasInf) swatch(sc.over_rgb, "+inf (nothing overhead)");
  }

  function modeNames() {
    return (state.summary ? state.summary.layer_names : []).filter((n) => n.startsWith("feasible/")).map((n) => n.slice(9));
  }

  function fmt(x) {
    if (!Number.isFinite(x)) return String(x);
    return Math.abs(x) >= 100 ? x.toFixed(0) : Math.abs(x) >= 1 ? x.toFixed(2) : x.toFixed(3);
  }

  // ------------------------------------------------------------------ overlays
  function toCanvas(x, y) {
    const g = state.data.grid, r = g.resolution, k = state.k;
    return [((x - g.origin[0]) / r) * k, (state.data.rows - (y - g.origin[1]) / r) * k];
  }

  function drawOverlay() {
    const c = $("overlay-canvas"), ctx = c.getContext("2d");
    ctx.clearRect(0, 0, c.width, c.height);
    if (!state.data) return;
    const { rows, cols, observed } = state.data, k = state.k;
    if ($("coverage").checked && observed) {
      ctx.strokeStyle = "rgba(0, 90, 255, 0.9)";
      ctx.lineWidth = 1;
      ctx.beginPath();
      const seen = (i, j) => i >= 0 && j >= 0 && i < rows && j < cols && observed[i * cols + j] > 0;
      for (let i = 0; i < rows; i++) {
        for (let j = 0; j < cols; j++) {
          if (!seen(i, j)) continue;
          const x0 = j * k, y0 = (rows - 1 - i) * k;       // top-left corner of the cell on the canvas
          if (!seen(i + 1, j)) { ctx.moveTo(x0, y0 + 0.5); ctx.lineTo(x0 + k, y0 + 0.5); }
          if (!seen(i - 1, j)) { ctx.moveTo(x0, y0 + k - 0.5); ctx.lineTo(x0 + k, y0 + k - 0.5); }
          if (!seen(i, j - 1)) { ctx.moveTo(x0 + 0.5, y0); ctx.lineTo(x0 + 0.5, y0 + k); }
          if (!seen(i, j + 1)) { ctx.moveTo(x0 + k - 0.5, y0); ctx.lineTo(x0 + k - 0.5, y0 + k); }
        }
      }
      ctx.stroke();
    }
    if (!$("overlays").checked) return;
    const ov = state.overlay || {};
    const plan = ov.plan;
    if (plan && plan.waypoints && plan.waypoints.length) {
      ctx.strokeStyle = "deepskyblue"; ctx.fillStyle = "deepskyblue"; ctx.lineWidth = 2;
      ctx.beginPath();
      plan.waypoints.forEach((w, n) => { const [px, py] = toCanvas(w[0], w[1]); n ? ctx.lineTo(px, py) : ctx.moveTo(px, py); });
      ctx.stroke();
      const [sx, sy] = toCanvas(plan.waypoints[0][0], plan.waypoints[0][1]);
      ctx.beginPath(); ctx.arc(sx, sy, 4, 0, 2 * Math.PI); ctx.fill();
      const last = plan.waypoints[plan.waypoints.length - 1];
      star(ctx, ...toCanvas(last[0], last[1]), 8);
    }
    const g = state.data.grid;
    if (ov.pose) {
      const [px, py] = toCanvas(ov.pose.x, ov.pose.y), a = ov.pose.yaw, L = Math.max(10, 2.5 * k);
      ctx.fillStyle = "magenta"; ctx.strokeStyle = "black"; ctx.lineWidth = 1;
      ctx.beginPath();
      ctx.moveTo(px + L * Math.cos(a), py - L * Math.sin(a));
      ctx.lineTo(px + 0.5 * L * Math.cos(a + 2.4), py - 0.5 * L * Math.sin(a + 2.4));
      ctx.lineTo(px + 0.5 * L * Math.cos(a - 2.4), py - 0.5 * L * Math.sin(a - 2.4));
      ctx.closePath(); ctx.fill(); ctx.stroke();
    } else {
      const [px, py] = toCanvas(g.origin[0] + (cols * g.resolution) / 2, g.origin[1] + (rows * g.resolution) / 2);
      ctx.strokeStyle = "magenta"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(px, py, Math.max(5, k), 0, 2 * Math.PI); ctx.stroke();
    }
  }

  function star(ctx, x, y, r) {
    ctx.beginPath();
    for (let n = 0; n < 10; n++) {
      const a = -Math.PI / 2 + (n * Math.PI) / 5, rr = n % 2 ? r / 2.5 : r;
      n ? ctx.lineTo(x + rr * Math.cos(a), y + rr * Math.sin(a)) : ctx.moveTo(x + rr * Math.cos(a), y + rr * Math.sin(a));
    }
    ctx.closePath(); ctx.fill();
  }

  function info() {
    const s = state.summary, d = state.data;
    if (!s || !d) return;
    const cells = d.rows * d.cols;
    let observed = 0;
    if (d.observed) for (const v of d.observed) if (v > 0) observed++;
    const pct = (n) => `${n.toLocaleString()} of ${cells.toLocaleString()} (${((100 * n) / cells).toFixed(1)} %)`;
    const ov = state.overlay || {};
    const rows = [
      ["map", s.id], ["frame", s.frame_id], ["scans", String(s.scans)],
      ["stamp", s.stamp == null ? "none yet" : `${s.stamp.toFixed(3)} s`],
      ["known cells", pct(s.known_cells)], ["seen by a scan", pct(observed)],
      ["grid", `${d.cols} x ${d.rows} cells of ${s.grid.resolution} m, origin (${s.grid.origin.map(fmt).join(", ")})`],
      ["pose", ov.pose ? `(${fmt(ov.pose.x)}, ${fmt(ov.pose.y)}) m, ${(ov.pose.yaw * 180 / Math.PI).toFixed(1)}°` : "not posted (marker: map centre)"],
      ["plan", ov.plan ? `${ov.plan.waypoints.length} waypoints${ov.plan.cost != null ? ", cost " + fmt(ov.plan.cost) : ""}` : "none"],
    ];
    const dl = $("info");
    dl.textContent = "";
    for (const [k, v] of rows) {
      const dt = document.createElement("dt"), dd = document.createElement("dd");
      dt.textContent = k; dd.textContent = v;
      dl.append(dt, dd);
    }
  }

  // ------------------------------------------------------------------ controls and polling
  function fillLayers() {
    const sel = $("layer"), names = state.summary ? state.summary.layer_names : [];
    if (sel.options.length === names.length && [...sel.options].every((o, n) => o.value === names[n])) return;
    sel.textContent = "";
    for (const n of names) sel.append(new Option(n, n, false, n === state.layer));
    if (!names.includes(state.layer) && names.length) state.layer = names.includes("cost") ? "cost" : names[0];
    sel.value = state.layer;
  }

  function fillYaw(bins) {
    const box = $("yaw-box"), sel = $("yaw");
    box.hidden = !bins;
    if (!bins || sel.options.length === bins + 1) { if (bins) sel.value = state.yaw; return; }
    sel.textContent = "";
    sel.append(new Option("all (share of bins)", "share"));
    for (let b = 0; b < bins; b++) sel.append(new Option(`bin ${b}: ${(b * 360 / bins).toFixed(1)}°`, String(b)));
    sel.value = state.yaw;
  }

  async function listMaps() {
    const { maps } = await getJSON("v1/maps");
    const sel = $("map");
    const ids = maps.map((m) => m.id);
    if (state.mapId && !ids.includes(state.mapId)) ids.unshift(state.mapId);
    if (!state.mapId && ids.length) { state.mapId = ids[0]; state.dirty = true; }
    if ([...sel.options].map((o) => o.value).join() !== ids.join()) {
      sel.textContent = "";
      if (!ids.length) sel.append(new Option("(no map)", ""));
      for (const id of ids) sel.append(new Option(id, id));
    }
    sel.value = state.mapId;
  }

  async function refresh() {
    if (state.ticks % 5 === 0 || !state.mapId) await listMaps();
    state.ticks += 1;
    if (!state.mapId) { status("no map on this server yet (POST /v1/maps)"); return; }
    const id = encodeURIComponent(state.mapId);
    const summary = await getJSON(`v1/maps/${id}?layers=`);
    state.summary = summary;
    fillLayers();
    const key = `${summary.id}|${summary.scans}|${summary.stamp}|${summary.grid.origin}`;
    if (key !== state.summaryKey || state.dirty) {
      const want = state.layer === "observed_count" ? "observed_count" : `${state.layer},observed_count`;
      const full = await getJSON(`v1/maps/${id}?layers=${encodeURIComponent(want)}`);
      if (!state.scales[state.layer]) state.scales[state.layer] = await getJSON(`viewer/scales.json?layers=${encodeURIComponent(state.layer)}`);
      const arr = decodeArray(full.layers[state.layer]);
      const [rows, cols] = full.grid.shape;
      state.data = { grid: full.grid, rows, cols, arr, observed: decodeArray(full.layers.observed_count).values };
      state.summary = full;
      fillYaw(arr.shape.length === 3 ? arr.shape[0] : 0);
      state.summaryKey = key;
      state.dirty = false;
      state.overlay = await getJSON(`v1/maps/${id}/overlay`);
      render();
    } else {
      const ov = await getJSON(`v1/maps/${id}/overlay`);
      if (!state.overlay || ov.revision !== state.overlay.revision) { state.overlay = ov; drawOverlay(); info(); }
    }
    status(`updated ${new Date().toLocaleTimeString()}`);
  }

  async function loop() {
    try { await refresh(); } catch (e) { status(String(e.message || e), true); }
    setTimeout(loop, POLL_MS);
  }

  function syncURL() {
    const q = new URLSearchParams(location.search);
    q.set("map", state.mapId); q.set("layer", state.layer); q.set("yaw", state.yaw);
    history.replaceState(null, "", `${location.pathname}?${q}`);
  }

  $("map").addEventListener("change", (e) => { state.mapId = e.target.value; state.dirty = true; syncURL(); });
  $("layer").addEventListener("change", (e) => { state.layer = e.target.value; state.dirty = true; syncURL(); });
  $("yaw").addEventListener("change", (e) => { state.yaw = e.target.value; syncURL(); render(); });
  $("coverage").addEventListener("change", drawOverlay);
  $("overlays").addEventListener("change", drawOverlay);
  const tokenBox = $("token");
  tokenBox.value = state.token;
  tokenBox.addEventListener("change", (e) => {
    state.token = e.target.value.trim(); sessionStorage.setItem("sre-token", state.token); state.dirty = true;
  });
  $("layer-canvas").addEventListener("mousemove", (e) => {
    if (!state.data) return;
    const rect = e.target.getBoundingClientRect(), k = state.k, { rows, cols, grid } = state.data;
    const j = Math.floor((e.clientX - rect.left) / k), i = rows - 1 - Math.floor((e.clientY - rect.top) / k);
    if (i < 0 || j < 0 || i >= rows || j >= cols) return;
    const v = cellValues()[i * cols + j];
    const x = grid.origin[0] + (j + 0.5) * grid.resolution, y = grid.origin[1] + (i + 0.5) * grid.resolution;
    $("hover").textContent = `cell (row ${i}, col ${j}) at (${fmt(x)}, ${fmt(y)}) m: ${Number.isNaN(v) ? "unknown" : fmt(v)}`;
  });

  // For tests and scripts: where a cell is drawn, and how many times the layer was drawn.
  window.sreViewer = {
    state,
    get renders() { return state.renders; },
    cellCenter(i, j) {
      const rect = $("layer-canvas").getBoundingClientRect(), k = state.k;
      return { x: rect.left + (j + 0.5) * k, y: rect.top + (state.data.rows - 1 - i + 0.5) * k };
    },
  };
  loop();
})();
