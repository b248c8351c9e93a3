// tentacle dashboard: fills the server-rendered pages from the JSON API and keeps them live.
// Every value goes into the page as text (textContent), never as HTML. Live updates poll a
// small /state document every POLL_MS and refetch the rest only when it changed.
"use strict";

const POLL_MS = 1500;
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"];
const PLOT_CONFIG = { responsive: true, displaylogo: false };
const LEGEND = { orientation: "h", x: 0, y: 1.12 };
// plotly draws each marker as an SVG node: beyond this many points a series is a line only.
const MAX_MARKERS = 400;
// Rows of the trials table drawn at first (all of them on request): a long campaign's
// table would otherwise cost the browser seconds on every update.
const TABLE_ROWS = 500;
const dashboard = { renders: 0, polls: 0, errors: [] };
window.tentacleDashboard = dashboard;

const boot = JSON.parse(document.body.dataset.boot || "{}");
const enc = encodeURIComponent;

async function getJSON(url) {
  const response = await fetch(url, { credentials: "same-origin", cache: "no-store" });
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
  return response.json();
}

function fmt(value, digits = 4) {
  if (value === null || value === undefined) return "–";
  if (typeof value === "number") return Number(value.toPrecision(digits)).toString();
  return String(value);
}

// The best trial's objective in its display unit (progress.best.display), with the unit.
function bestText(best) {
  return best.unit ? `${fmt(best.display)} ${best.unit}` : fmt(best.display);
}

function duration(seconds) {
  if (seconds === null || seconds === undefined) return "–";
  const s = Math.round(seconds);
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60);
  return h > 0 ? `${h} h ${m} min` : m > 0 ? `${m} min ${s % 60} s` : `${s} s`;
}

function setText(id, text) {
  const el = document.getElementById(id);
  if (el) el.textContent = text;
}

function cell(row, text, href) {
  const td = row.insertCell();
  if (href) {
    const a = document.createElement("a");
    a.href = href;
    a.textContent = text;
    td.appendChild(a);
  } else {
    td.textContent = text;
  }
  return td;
}

function faultsText(faults) {
  const parts = Object.entries(faults || {}).filter(([, n]) => n > 0).map(([k, n]) => `${k} ${n}`);
  return parts.length ? parts.join(", ") : "none";
}

function showLive(ok, text) {
  const el = document.getElementById("live");
  if (!el) return;
  el.textContent = text;
  el.className = ok ? "live ok" : "live stale";
}

// Poll `stateUrl`; call `refresh()` whenever its document changes (and once at start).
function keepLive(stateUrl, refresh) {
  let last = null, busy = false;
  async function tick() {
    if (busy) return;
    busy = true;
    try {
      const state = JSON.stringify(await getJSON(stateUrl));
      dashboard.polls += 1;
      if (state !== last) {
        await refresh();
        last = state;
        dashboard.renders += 1;
      }
      showLive(true, `live · ${new Date().toLocaleTimeString()}`);
    } catch (err) {
      dashboard.errors.push(String(err));
      showLive(false, `not updating: ${err.message}`);
    } finally {
      busy = false;
    }
  }
  tick();
  setInterval(tick, POLL_MS);
}

// ------------------------------------------------------------------ campaign list

async function renderCampaigns() {
  const doc = await getJSON("/api/campaigns");
  const body = document.querySelector("#campaigns tbody");
  body.replaceChildren();
  if (!doc.campaigns.length) {
    const row = body.insertRow();
    cell(row, "no campaigns yet").colSpan = 9;
  }
  for (const c of doc.campaigns) {
    const p = c.progress, row = body.insertRow();
    cell(row, c.name, `/campaigns/${enc(c.name)}`);
    cell(row, c.status).className = `status ${c.status}`;
    cell(row, `${p.finished_slots} of ${p.max_trials ?? "?"} (${c.trials} attempts)`);
    cell(row, duration(p.elapsed_seconds));
    cell(row, duration(p.eta_seconds));
    cell(row, p.best ? `${bestText(p.best)} (trial ${p.best.index})` : "–");
    cell(row, faultsText(p.faults));
    cell(row, (p.last_update || "").slice(0, 19).replace("T", " "));
    cell(row, p.rigs.join(", "));
  }
}

// ------------------------------------------------------------------ campaign page

// objectiveScale: the trials document is SI; the table shows the objective in its display
// unit (degrees for the tip deflection), as its column header says.
const table = { trials: [], key: "index", dir: 1, all: false, objectiveScale: 1 };

function renderTrialRows() {
  const body = document.querySelector("#trials tbody");
  const { key, dir } = table;
  const rows = [...table.trials].sort((a, b) => {
    const x = a[key], y = b[key];
    if (x === y) return a.index - b.index || a.attempt - b.attempt;
    if (x === null || x === undefined) return 1;
    if (y === null || y === undefined) return -1;
    return (x < y ? -1 : 1) * dir;
  });
  const fresh = document.createElement("tbody");
  const shown = table.all ? rows : rows.slice(0, TABLE_ROWS);
  for (const t of shown) {
    const row = fresh.insertRow();
    // An excluded trial (`results exclude`) is struck through, its reason and notes shown.
    row.className = `status-${t.status}` + (t.excluded ? " excluded" : "");
    const marks = [
      ...(t.excluded ? [`excluded: ${t.excluded}`] : []),
      ...(t.notes || []).map((n) => `note: ${n}`),
    ];
    const link = `/campaigns/${enc(boot.campaign)}/trials/${t.index}?attempt=${t.attempt}`;
    cell(row, String(t.index), link);
    cell(row, String(t.attempt));
    cell(row, t.status);
    cell(row, [t.reason || "", ...marks].filter(Boolean).join("; "));
    cell(row, fmt(t.frequency_hz));
    cell(row, fmt(t.ratio, 3));
    cell(row, t.amplitude_rad === null ? "–" : fmt(t.amplitude_rad * DEG, 3));
    cell(row, t.offset_rad === null ? "–" : fmt(t.offset_rad * DEG, 3));
    // The wave the rig played (its recording's), with an asymmetric wave's rise fraction.
    cell(row, !t.wave_shape ? "–" : t.rise_fraction === null ? t.wave_shape : `${t.wave_shape} ${fmt(t.rise_fraction, 3)}`);
    cell(row, t.objective === null ? "–" : fmt(t.objective * table.objectiveScale));
    cell(row, fmt(t.twi, 3));
    cell(row, t.tip_deflection_rad === null ? "–" : fmt(t.tip_deflection_rad * DEG, 3));
    cell(row, fmt(t.thrust_mean_n, 3));
    cell(row, t.proposal_phase || "–");
    cell(row, (t.finished_at || "").slice(0, 19).replace("T", " "));
  }
  body.replaceWith(fresh);
  const more = document.getElementById("more-rows");
  more.hidden = shown.length === rows.length;
  more.textContent = `show all ${rows.length} rows (${shown.length} shown)`;
}

function setupSorting() {
  document.getElementById("more-rows").addEventListener("click", () => {
    table.all = true;
    renderTrialRows();
  });
  for (const th of document.querySelectorAll("#trials th")) {
    th.addEventListener("click", () => {
      table.dir = table.key === th.dataset.key ? -table.dir : 1;
      table.key = th.dataset.key;
      renderTrialRows();
    });
  }
}

function markers(n, withLine) {
  if (n > MAX_MARKERS) return "lines";
  return withLine ? "lines+markers" : "markers";
}

function drawBest(doc) {
  const b = doc.best_so_far;
  const many = b.index.length > MAX_MARKERS;
  Plotly.react("plot-best", [
    { x: b.index, y: b.objective, mode: many ? "lines" : "markers", name: "trial",
      marker: { color: "#999" }, line: { color: "#bbb", width: 0.5 } },
    { x: b.index, y: b.best, mode: "lines", name: "best so far", line: { shape: "hv", color: COLOURS[0] } },
    // The twin's prediction of each trial (the prior's twin, or the rig's): a drifting rig
    // or a wrong twin shows as measured points away from these.
    ...(doc.twin ? [{ x: doc.twin.index, y: doc.twin.prediction, mode: markers(doc.twin.index.length, false),
      name: "twin", customdata: doc.twin.difference,
      hovertemplate: "twin %{y:.4g}, measured - twin %{customdata:.3g}<extra></extra>",
      marker: { symbol: "x", color: COLOURS[1] } }] : []),
  ], {
    margin: { t: 30, r: 10 }, xaxis: { title: { text: "trial" } }, legend: LEGEND,
    yaxis: { title: { text: doc.objective.label } }, height: 300,
  }, PLOT_CONFIG);
}

// The amplitude is a continuous setting: one colour scale (viridis without its palest
// yellow, as the matplotlib figures: orchestrator.reports.figure_style.sequential_cmap),
// read off its colour bar, never a colour per amplitude bin.
const AMPLITUDE_SCALE = [
  [0.0, "#440154"], [0.2, "#443a83"], [0.4, "#306a8e"], [0.6, "#20928c"], [0.8, "#3bbb75"], [1.0, "#9bd93c"],
];

function scaleColour(value, lo, hi) {
  const u = hi > lo ? Math.min(1, Math.max(0, (value - lo) / (hi - lo))) : 0.5;
  let k = 1;
  while (k < AMPLITUDE_SCALE.length - 1 && AMPLITUDE_SCALE[k][0] < u) k += 1;
  const [u0, c0] = AMPLITUDE_SCALE[k - 1], [u1, c1] = AMPLITUDE_SCALE[k];
  const w = (u - u0) / (u1 - u0);
  const channel = (i) => Math.round(parseInt(c0.substr(i, 2), 16) * (1 - w) + parseInt(c1.substr(i, 2), 16) * w);
  return `rgb(${channel(1)}, ${channel(3)}, ${channel(5)})`;
}

function drawFig5(doc) {
  const traces = [];
  const ratioTitle = doc.fig5 ? `f / f0 (f0 = ${fmt(doc.fig5.f0_hz, 3)} Hz)` : "f / f0";
  const series = doc.fig5 ? doc.fig5.series : [];
  const all = series.flatMap((s) => s.amplitudes_deg).filter((a) => Number.isFinite(a));
  let lo = all.length ? Math.min(...all) : 0, hi = all.length ? Math.max(...all) : 1;
  if (hi - lo < 1e-9) { lo -= 1; hi += 1; }  // one amplitude: a scale around it
  series.forEach((s, i) => {
    const n = s.ratio.length;
    // Each marker is its own trial's amplitude on the scale; the colour bar is drawn once.
    const marker = (symbol) => ({ color: s.amplitudes_deg, colorscale: AMPLITUDE_SCALE, cmin: lo, cmax: hi, symbol,
      showscale: i === 0, colorbar: { title: { text: "amplitude A (deg)" }, thickness: 12 } });
    const common = { x: s.ratio, customdata: s.index, showlegend: false,
      hovertemplate: "trial %{customdata}: A = %{marker.color:.3g} deg<extra></extra>" };
    const sweep = { color: scaleColour(s.amplitude_deg, lo, hi) };
    // Irregular optimiser samples are points with +-1 s.d. bars; only a regular sweep gets
    // the paper's k = 3 moving average (orchestrator.reports.write.is_regular).
    const spread = { type: "data", array: s.thrust_std_n, visible: true, thickness: 1, width: 2, color: sweep.color };
    traces.push({ ...common, y: s.thrust_n, mode: n <= MAX_MARKERS ? "markers" : "lines", line: sweep,
      error_y: spread, marker: marker("circle"), xaxis: "x", yaxis: "y" });
    if (s.regular) {
      traces.push({ x: s.ratio, y: s.thrust_smooth_n, mode: "lines", line: sweep, showlegend: false,
        hoverinfo: "skip", xaxis: "x", yaxis: "y" });
    }
    traces.push({ ...common, y: s.tip_deflection_deg, mode: markers(n, s.regular), line: sweep,
      marker: { ...marker("circle-open"), showscale: false }, xaxis: "x2", yaxis: "y2" });
    traces.push({ ...common, y: s.twi, mode: markers(n, s.regular), line: sweep,
      marker: { ...marker("circle-open"), showscale: false }, xaxis: "x3", yaxis: "y3" });
  });
  Plotly.react("plot-fig5", traces, {
    grid: { rows: 1, columns: 3, pattern: "independent" }, height: 360, margin: { t: 30 },
    xaxis: { title: { text: ratioTitle } }, xaxis2: { title: { text: ratioTitle } }, xaxis3: { title: { text: ratioTitle } },
    yaxis: { title: { text: "thrust (N)" } }, yaxis2: { title: { text: "tip deflection (deg)" } },
    yaxis3: { title: { text: "TWI" } },
  }, PLOT_CONFIG);
}

async function drawPosterior() {
  const doc = await getJSON(`/api/campaigns/${enc(boot.campaign)}/posterior`);
  if (!doc.grid) {
    setText("posterior-note", "needs at least two completed trials");
    return;
  }
  const g = doc.grid, t = doc.trials;
  const subset = doc.fitted_on < doc.completed ? ` (an evenly spaced ${doc.fitted_on} of them)` : "";
  setText("posterior-note", `refitted on ${doc.completed} completed trials${subset}`);
  const ratio = (hz) => hz.map((f) => f / doc.f0_hz);
  const marks = (axes) => ({
    x: ratio(t.frequency_hz), y: t.amplitude_deg, text: t.index.map((k) => `trial ${k}`), mode: "markers",
    marker: { color: "white", line: { color: "black", width: 1 }, size: 7 }, showlegend: false, ...axes,
  });
  const best = doc.best;
  // The best observed trial (a ring) and the best by the model (a star), on both panels.
  const bestMarks = (axes, first) => !best ? [] : [
    { x: ratio([best.observed.frequency_hz]), y: [best.observed.amplitude_deg], mode: "markers",
      name: "best observed", legendgroup: "observed", showlegend: first, ...axes,
      marker: { symbol: "circle-open", size: 16, color: "#D55E00", line: { width: 3 } } },
    { x: ratio([best.model.frequency_hz]), y: [best.model.amplitude_deg], mode: "markers",
      name: "best by the model", legendgroup: "model", showlegend: first, ...axes,
      marker: { symbol: "star", size: 16, color: "#D55E00", line: { color: "black", width: 1 } } },
  ];
  setText("best-by-model", !best ? "" :
    `best by the model: f = ${fmt(best.model.frequency_hz, 4)} Hz, A = ${fmt(best.model.amplitude_deg, 4)} deg, ` +
    `${doc.label} ${fmt(best.model.mean, 4)} (${Math.round(100 * best.credibility)}% credible interval ` +
    `${fmt(best.model.ci_low, 4)} to ${fmt(best.model.ci_high, 4)}; nearest trial ${best.model.nearest_trial}); ` +
    `best observed: trial ${best.observed.index}, ${fmt(best.observed.objective, 4)}`);
  Plotly.react("plot-posterior", [
    { type: "contour", x: ratio(g.frequency_hz), y: g.amplitude_deg, z: g.mean, colorscale: "Viridis",
      colorbar: { x: 0.45, title: { text: `mean of ${doc.label}`, side: "right" } }, xaxis: "x", yaxis: "y" },
    marks({ xaxis: "x", yaxis: "y" }),
    ...bestMarks({ xaxis: "x", yaxis: "y" }, true),
    { type: "contour", x: ratio(g.frequency_hz), y: g.amplitude_deg, z: g.std, colorscale: "Cividis",
      colorbar: { title: { text: `s.d. of ${doc.label}`, side: "right" } }, xaxis: "x2", yaxis: "y2" },
    marks({ xaxis: "x2", yaxis: "y2" }),
    ...bestMarks({ xaxis: "x2", yaxis: "y2" }, false),
  ], {
    grid: { rows: 1, columns: 2, pattern: "independent", xgap: 0.15 }, height: 380, margin: { t: best ? 40 : 10 },
    legend: LEGEND,
    xaxis: { title: { text: `f / f0 (f0 = ${fmt(doc.f0_hz, 3)} Hz)` } },
    xaxis2: { title: { text: `f / f0 (f0 = ${fmt(doc.f0_hz, 3)} Hz)` } },
    yaxis: { title: { text: "A (deg)" } }, yaxis2: { title: { text: "A (deg)" } },
  }, PLOT_CONFIG);
}

// Several objectives: every completed trial in the space of the first two objectives (the
// front filled, the rest hollow, a missed constraint a cross), the front as a staircase, and
// the hypervolume after each trial beside it (docs/dashboard.md).
async function drawPareto() {
  const doc = await getJSON(`/api/campaigns/${enc(boot.campaign)}/pareto`);
  if (!doc.trials || doc.trials.index.length === 0) {
    setText("pareto-note", "no completed trial yet");
    return;
  }
  const t = doc.trials, [ox, oy] = doc.objectives;
  const pick = (keep) => t.index.map((k, i) => i).filter(keep);
  const points = (rows, name, marker) => ({
    x: rows.map((i) => t.values[0][i]), y: rows.map((i) => t.values[1][i]),
    text: rows.map((i) => `trial ${t.index[i]}`), mode: "markers", name, marker, xaxis: "x", yaxis: "y",
  });
  const front = pick((i) => t.on_front[i]).sort((a, b) => t.values[0][a] - t.values[0][b]);
  const others = pick((i) => !t.on_front[i] && t.feasible[i]);
  const infeasible = pick((i) => !t.feasible[i]);
  setText("pareto-note", `${front.length} of ${t.index.length} completed trials on the front` +
    (doc.objectives.length > 2 ? ` (of ${doc.objectives.length} objectives, the first two drawn)` : ""));
  Plotly.react("plot-pareto", [
    points(others, "dominated", { symbol: "circle-open", color: "#999", size: 8 }),
    points(infeasible, "misses a constraint", { symbol: "x", color: "#CC79A7", size: 8 }),
    { ...points(front, "Pareto front", { color: COLOURS[0], size: 10 }), mode: "lines+markers",
      // The edge of the dominated region: from each front point (sorted by the first
      // objective) straight across to the next one's level on the side it dominates.
      line: { shape: ox.direction === "maximize" ? "vh" : "hv", color: COLOURS[0] } },
    { x: doc.hypervolume.index, y: doc.hypervolume.value, mode: markers(doc.hypervolume.index.length, true),
      name: "hypervolume", line: { shape: "hv", color: COLOURS[1] }, xaxis: "x2", yaxis: "y2" },
  ], {
    grid: { rows: 1, columns: 2, pattern: "independent", xgap: 0.15 }, height: 380, margin: { t: 30 },
    legend: LEGEND,
    xaxis: { title: { text: `${ox.label} (${ox.direction})` } },
    yaxis: { title: { text: `${oy.label} (${oy.direction})` } },
    xaxis2: { title: { text: "trial" } }, yaxis2: { title: { text: "hypervolume" } },
  }, PLOT_CONFIG);
}

async function renderCampaign() {
  const base = `/api/campaigns/${enc(boot.campaign)}`;
  const t0 = performance.now();
  const [trials, figs] = await Promise.all([getJSON(`${base}/trials`), getJSON(`${base}/figures`)]);
  const t1 = performance.now();
  table.trials = trials.trials;
  table.objectiveScale = figs.objective.scale;
  renderTrialRows();
  const t2 = performance.now();
  const p = figs.progress;
  setText("status", figs.status);
  setText("status-reason", figs.status_reason || "");
  setText("trial-count", String(trials.trials.length));
  setText("progress", `${p.finished_slots} of ${p.max_trials ?? "?"}`);
  setText("elapsed", duration(p.elapsed_seconds));
  setText("eta", duration(p.eta_seconds));
  setText("best", p.best ? `${bestText(p.best)} (trial ${p.best.index})` : "–");
  setText("faults", faultsText(p.faults));
  drawBest(figs);
  drawFig5(figs);
  // Where the time goes, for benchmarks/bench_dashboard.py (milliseconds).
  dashboard.timings = { fetch: t1 - t0, table: t2 - t1, plots: performance.now() - t2 };
  if (!figs.fig5) {
    setText("posterior-note", "the stored campaign file does not parse: no search space to draw");
    return;
  }
  if (boot.objectives > 1) {
    drawPareto().catch((err) => {
      dashboard.errors.push(String(err));
      setText("pareto-note", `Pareto front unavailable: ${err.message}`);
    });
  }
  // The GP refit can take a while: drawn when ready, without holding up the rest.
  drawPosterior().catch((err) => {
    dashboard.errors.push(String(err));
    setText("posterior-note", `posterior unavailable: ${err.message}`);
  });
}

// ------------------------------------------------------------------ trial page

const DEG = 180 / Math.PI;

function line(x, y, name, extra = {}) {
  return { x, y, name, mode: "lines", ...extra };
}

function timeLayout(ytitle) {
  return { height: 260, margin: { t: 30 }, legend: LEGEND, xaxis: { title: { text: "device time (s)" } }, yaxis: { title: { text: ytitle } } };
}

async function renderTrial() {
  const doc = await getJSON(`/api/campaigns/${enc(boot.campaign)}/trials/${boot.index}/traces?attempt=${boot.attempt}`);
  const r = doc.recording;
  if (r) {
    Plotly.react("plot-angle", [
      line(r.t_s, (r.commanded_angle_rad || []).map((v) => v * DEG), "commanded"),
      line(r.t_s, (r.measured_angle_rad || []).map((v) => v * DEG), "measured"),
    ], timeLayout("servo angle (deg)"), PLOT_CONFIG);
    Plotly.react("plot-pressure", (r.pressure_kpa || []).map((p, j) => line(r.t_s, p, `p${j + 1}`)),
      timeLayout("pressure (kPa)"), PLOT_CONFIG);
    Plotly.react("plot-load", [line(r.t_s, r.thrust_n || [], "load cell")], timeLayout("thrust (N)"), PLOT_CONFIG);
  }
  const s = doc.shape;
  if (s) {
    const traces = s.coords.map((q, j) => line(s.t_s, q, `q${j + 1} estimated`, { line: { color: COLOURS[j] } }));
    (s.truth_q || []).forEach((q, j) => traces.push(
      line(s.truth_t_s, q, `q${j + 1} twin's truth`, { line: { color: COLOURS[j], dash: "dash" } })));
    Plotly.react("plot-q", traces, timeLayout("curvature coordinate"), PLOT_CONFIG);
  }
  const c = doc.cycle;
  if (c) {
    const traces = c.estimated_mm.map((pts, i) => line(pts.map((p) => p[0]), pts.map((p) => p[1]),
      `t = ${fmt(c.t_s[i], 4)} s`, { line: { color: `hsl(${(i * 300) / c.estimated_mm.length}, 70%, 45%)` } }));
    (c.truth_mm || []).forEach((pts, i) => traces.push(line(pts.map((p) => p[0]), pts.map((p) => p[1]),
      i === 0 ? "twin's truth" : "", { line: { color: "black", dash: "dash", width: 1 }, showlegend: i === 0 })));
    Plotly.react("plot-cycle", traces, {
      height: 420, margin: { t: 10 }, xaxis: { title: { text: "x (mm)" } },
      yaxis: { title: { text: "y (mm)" }, scaleanchor: "x" },
    }, PLOT_CONFIG);
  }
  dashboard.renders += 1;
}

// ------------------------------------------------------------------ start

document.addEventListener("DOMContentLoaded", () => {
  const page = document.body.dataset.page;
  if (page === "index") keepLive("/api/state", renderCampaigns);
  if (page === "campaign") {
    setupSorting();
    keepLive(`/api/campaigns/${enc(boot.campaign)}/state`, renderCampaign);
  }
  if (page === "trial") {
    renderTrial().then(() => showLive(true, "recorded trial"), (err) => {
      dashboard.errors.push(String(err));
      showLive(false, err.message);
    });
  }
});
