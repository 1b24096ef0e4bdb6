/* hypodyn study browser: sortable and filterable tables, live progress, Plotly overlays.
 *
 * Plain JavaScript, no build step. The page says what it is in <body data-page>; the data of
 * its plots is a JSON block (<script type="application/json" id="plot-data">). Every request
 * goes to this server only. */
"use strict";

const hypodyn = (() => {
  const METRICS = {
    dte_rms: { title: "DTE RMS", unit: "µm", scale: 1e6 },
    dte_peak_to_peak: { title: "DTE peak-to-peak", unit: "µm", scale: 1e6 },
    dynamic_force_rms: { title: "net dynamic mesh force RMS", unit: "kN", scale: 1e-3 },
    dynamic_factor: { title: "dynamic factor (peak / mean net mesh force)", unit: "", scale: 1,
                      free: true },
    max_pair_force: { title: "peak tooth-pair force", unit: "kN", scale: 1e-3 },
    separation_fraction: { title: "separation fraction (time out of contact)", unit: "",
                           scale: 1, max: 1 },
  };
  const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf",
                   "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"];
  // viridis, 9 stops
  const VIRIDIS = ["#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c", "#28ae80",
                   "#5ec962", "#addc30", "#fde725"];
  const MARKERS_BELOW = 30;  // points per curve under which markers are drawn
  const CONFIG = { responsive: true, displaylogo: false };

  const $ = (sel, root = document) => root.querySelector(sel);
  const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));

  function viridis(t) {
    if (!Number.isFinite(t)) return VIRIDIS[0];
    const x = Math.min(1, Math.max(0, t)) * (VIRIDIS.length - 1);
    const i = Math.min(VIRIDIS.length - 2, Math.floor(x));
    const f = x - i;
    const c = (hex, k) => parseInt(hex.slice(1 + 2 * k, 3 + 2 * k), 16);
    const mix = (k) => Math.round(c(VIRIDIS[i], k) * (1 - f) + c(VIRIDIS[i + 1], k) * f);
    return `rgb(${mix(0)},${mix(1)},${mix(2)})`;
  }

  function readData() {
    const node = $("#plot-data");
    return node ? JSON.parse(node.textContent) : null;
  }

  /* ---------------------------------------------------------------- colours of the runs */

  function colouring(data, runs, by) {
    if (data.group_by) {
      const groups = [...new Set(runs.map((r) => r.group))];
      const single = groups.length === 1;
      return { colour: (r, i) => PALETTE[(single ? i : groups.indexOf(r.group)) % PALETTE.length] };
    }
    const value = (r) => (by === "__index" || !by ? r.index : Number(r.parameters[by]));
    const values = runs.map(value).filter(Number.isFinite);
    const lo = Math.min(...values), hi = Math.max(...values);
    const t = (r) => (hi > lo ? (value(r) - lo) / (hi - lo) : 0.5);
    return { colour: (r) => viridis(t(r)), lo, hi, title: by === "__index" || !by ? "run" : by };
  }

  /* ---------------------------------------------------------------- overlay plots */

  function tracesFor(metric, runs, colours) {
    const m = METRICS[metric];
    const traces = [];
    const single = runs.length === 1;  // one run: a colour per direction, named by it
    runs.forEach((run, i) => {
      const colour = colours.colour(run, i);
      Object.entries(run.curves).forEach(([direction, curve], k) => {
        const y = curve[metric].map((v) => (v === null ? null : v * m.scale));
        traces.push({
          x: curve.mesh_frequency_hz, y, type: "scatter",
          mode: y.length < MARKERS_BELOW ? "lines+markers" : "lines",
          name: single ? direction : `${run.label} ${direction}`,
          legendgroup: single ? direction : run.id,
          line: { color: single ? PALETTE[k % PALETTE.length] : colour,
                  dash: direction === "down" ? "dash" : "solid", width: 1.6 },
          marker: { size: 5 },
          hovertemplate: `${run.label} (${direction})<br>%{x:.1f} Hz<br>%{y:.4g} ${m.unit}<extra></extra>`,
        });
      });
      const jx = [], jy = [], js = [];
      (run.jumps || []).forEach((j) => {
        const curve = run.curves[j.direction];
        if (!curve) return;
        const k = curve.mesh_frequency_hz.indexOf(j.to_hz);
        if (k < 0 || curve[metric][k] === null) return;
        jx.push(j.to_hz); jy.push(curve[metric][k] * m.scale);
        js.push(j.ratio > 1 ? "triangle-up" : "triangle-down");
      });
      if (jx.length) {
        traces.push({ x: jx, y: jy, type: "scatter", mode: "markers", showlegend: false,
                      legendgroup: run.id, name: `${run.label} jumps`,
                      marker: { symbol: js, size: 11, color: colour,
                                line: { color: "#000", width: 1 } },
                      hovertemplate: `${run.label}: jump at %{x:.1f} Hz<extra></extra>` });
      }
    });
    if (colours.title !== undefined && Number.isFinite(colours.lo) && colours.hi > colours.lo) {
      traces.push({ x: [null], y: [null], type: "scatter", mode: "markers", showlegend: false,
                    hoverinfo: "skip",
                    marker: { color: [colours.lo], cmin: colours.lo, cmax: colours.hi,
                              colorscale: VIRIDIS.map((c, i) => [i / (VIRIDIS.length - 1), c]),
                              showscale: true,
                              colorbar: { title: { text: colours.title, side: "right" },
                                          thickness: 12 } } });
    }
    return traces;
  }

  function bandsOf(runs) {
    const shapes = [];
    runs.forEach((run) => (run.bands_hz || []).forEach(([lo, hi]) => shapes.push({
      type: "rect", xref: "x", yref: "paper", x0: lo, x1: hi, y0: 0, y1: 1,
      fillcolor: "orange", opacity: 0.15, line: { width: 0 }, layer: "below" })));
    return shapes;
  }

  function drawOverlays(data, runs, by) {
    const colours = colouring(data, runs, by);
    const shapes = bandsOf(runs);
    const drawn = [];
    Object.keys(METRICS).forEach((metric) => {
      const node = document.getElementById(`plot-${metric}`);
      if (!node) return;
      const m = METRICS[metric];
      // a colour bar names the runs' colours; without one (a single run, a comparison) the
      // legend does, below the plot
      const legend = !colours.title || !(colours.hi > colours.lo);
      const layout = {
        title: { text: `${data.title}: ${m.title}`, font: { size: 14 } },
        margin: { l: 64, r: 16, t: 44, b: legend ? 96 : 48 }, height: legend ? 400 : 350,
        hovermode: "closest", showlegend: legend,
        legend: { font: { size: 10 }, orientation: "h", x: 0, y: -0.22, yanchor: "top" },
        xaxis: { title: { text: "mesh frequency (Hz)" } },
        yaxis: { title: { text: m.unit ? `${m.title} (${m.unit})` : m.title },
                 rangemode: m.free ? "normal" : "tozero" },
        shapes,
      };
      if (m.max) layout.yaxis.range = [0, m.max];
      drawn.push(Plotly.react(node, tracesFor(metric, runs, colours), layout, CONFIG));
    });
    return Promise.all(drawn);
  }

  function drawKv(analysis) {
    const node = document.getElementById(`kv-${analysis.id}`);
    const kv = analysis.kv;
    if (!node || !kv) return Promise.resolve();
    const layout = {
      title: { text: "per-tooth dynamic factor K_v over torque × speed", font: { size: 14 } },
      height: 360, margin: { l: 64, r: 16, t: 44, b: 48 },
      xaxis: { title: { text: "pinion speed (rpm)" } }, legend: { orientation: "h", y: -0.25 },
    };
    if (kv.pinion_torque.length === 1) {  // one torque: K_v against speed
      const row = kv.kv[0];
      const sim = kv.pinion_speed_rpm.map((s, j) => kv.simulated[0][j]);
      const lost = kv.pinion_speed_rpm.map((s, j) => kv.contact_loss[0][j]);
      layout.title.text = `per-tooth dynamic factor K_v at ${kv.pinion_torque[0]} N·m`;
      layout.yaxis = { title: { text: "K_v" } };
      const traces = [{ type: "scatter", mode: "lines+markers", x: kv.pinion_speed_rpm, y: row,
                        name: "K_v (simulated points marked)", line: { color: PALETTE[0] },
                        marker: { size: sim.map((x) => (x ? 7 : 0)) },
                        hovertemplate: "%{x:.0f} rpm: K_v %{y:.4f}<extra></extra>" }];
      const lx = kv.pinion_speed_rpm.filter((s, j) => lost[j]);
      if (lx.length) {
        traces.push({ type: "scatter", mode: "markers", x: lx,
                      y: row.filter((v, j) => lost[j]), name: "contact loss",
                      marker: { symbol: "x", size: 10, color: "#d62728" } });
      }
      return Plotly.react(node, traces, layout, CONFIG);
    }
    const sx = [], sy = [], lx = [], ly = [];
    kv.pinion_torque.forEach((t, i) => kv.pinion_speed_rpm.forEach((s, j) => {
      if (kv.simulated[i][j]) { sx.push(s); sy.push(t); }
      if (kv.contact_loss[i][j]) { lx.push(s); ly.push(t); }
    }));
    const cells = kv.pinion_torque.length * kv.pinion_speed_rpm.length;
    const traces = [
      { type: "heatmap", x: kv.pinion_speed_rpm, y: kv.pinion_torque, z: kv.kv,
        colorscale: "Viridis", colorbar: { title: { text: "K_v" } },
        texttemplate: kv.pinion_speed_rpm.length <= 12 && cells <= 120 ? "%{z:.3f}" : "",
        hovertemplate: "%{x:.0f} rpm, %{y:.0f} N·m: K_v %{z:.4f}<extra></extra>" },
      { type: "scatter", mode: "markers", x: sx, y: sy, name: "simulated point",
        marker: { symbol: "circle-open", size: 14, color: "#fff", line: { width: 2 } } },
    ];
    if (lx.length) {
      traces.push({ type: "scatter", mode: "markers", x: lx, y: ly, name: "contact loss",
                    marker: { symbol: "x", size: 10, color: "#d62728" } });
    }
    layout.yaxis = { title: { text: "pinion torque (N·m)" } };
    return Plotly.react(node, traces, layout, CONFIG);
  }

  function markReady(started) {
    document.body.dataset.plotsReady = String(Math.round(performance.now()));
    document.body.dataset.plotsDrawMs = String(Math.round(performance.now() - started));
  }

  /* ---------------------------------------------------------------- tables */

  function cellValue(cell) {
    const raw = cell.dataset.sort !== undefined ? cell.dataset.sort : cell.textContent.trim();
    const num = Number(raw);
    return raw !== "" && Number.isFinite(num) ? num : raw.toLowerCase();
  }

  function sortable(table, onChange) {
    $$("thead th", table).forEach((th, col) => {
      if (th.classList.contains("nosort")) return;
      th.classList.add("sortable");
      th.tabIndex = 0;
      const sort = () => {
        const asc = th.dataset.order !== "asc";
        $$("thead th", table).forEach((h) => delete h.dataset.order);
        th.dataset.order = asc ? "asc" : "desc";
        table.dataset.sortCol = String(col);
        table.dataset.sortAsc = String(asc);
        applySort(table);
        if (onChange) onChange();
      };
      th.addEventListener("click", sort);
      th.addEventListener("keydown", (e) => { if (e.key === "Enter") sort(); });
    });
  }

  function applySort(table) {
    if (table.dataset.sortCol === undefined) return;
    const col = Number(table.dataset.sortCol), asc = table.dataset.sortAsc === "true";
    const body = table.tBodies[0];
    const rows = Array.from(body.rows);
    rows.sort((a, b) => {
      const x = cellValue(a.cells[col]), y = cellValue(b.cells[col]);
      const empty = (v) => v === "" || v === "—";
      if (empty(x) !== empty(y)) return empty(x) ? 1 : -1;  // blanks last
      const c = typeof x === typeof y ? (x < y ? -1 : x > y ? 1 : 0) : String(x).localeCompare(String(y));
      return asc ? c : -c;
    });
    rows.forEach((r) => body.appendChild(r));
  }

  const OPS = { ">": (a, b) => a > b, ">=": (a, b) => a >= b, "<": (a, b) => a < b,
                "<=": (a, b) => a <= b, "=": (a, b) => a === b, "!=": (a, b) => a !== b };

  function headerIndex(table, name) {
    const want = name.trim().toLowerCase();
    const heads = $$("thead th", table).map((th) => th.textContent.trim().toLowerCase());
    let i = heads.indexOf(want);
    if (i < 0) i = heads.findIndex((h) => h.replace(/\s*\([^)]*\)\s*$/, "") === want);
    return i;
  }

  /** Parse a filter text into predicates on a row; returns {test, error}. */
  function parseFilter(table, text) {
    const terms = text.split(",").map((t) => t.trim()).filter(Boolean);
    const tests = [];
    for (const term of terms) {
      const m = term.match(/^(.+?)\s*(>=|<=|!=|=|>|<)\s*(.+)$/);
      if (!m) {
        const word = term.toLowerCase();
        tests.push((row) => row.textContent.toLowerCase().includes(word));
        continue;
      }
      const col = headerIndex(table, m[1]);
      if (col < 0) return { error: `unknown column '${m[1].trim()}'` };
      const op = OPS[m[2]];
      const wanted = Number(m[3]);
      tests.push((row) => {
        const v = cellValue(row.cells[col]);
        if (Number.isFinite(wanted) && typeof v === "number") return op(v, wanted);
        return op(String(v), m[3].trim().toLowerCase());
      });
    }
    return { test: (row) => tests.every((t) => t(row)) };
  }

  function filterable(table, input, onChange) {
    const apply = () => {
      const { test, error } = parseFilter(table, input.value);
      input.setCustomValidity(error || "");
      input.title = error || "";
      if (error) return;
      let shown = 0;
      Array.from(table.tBodies[0].rows).forEach((row) => {
        const ok = test(row);
        row.hidden = !ok;
        shown += ok ? 1 : 0;
      });
      const counter = $("#runs-shown");
      if (counter) counter.textContent = String(shown);
      if (onChange) onChange();
    };
    input.addEventListener("input", apply);
    return apply;
  }

  function picker(form, kind) {
    const button = $("button[type=submit]", form);
    const update = () => {
      const n = $$("input[name=pick]:checked", form).length;
      button.disabled = n < (kind === "runs" ? 1 : 2) ;
    };
    form.addEventListener("change", update);
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      const ids = $$("input[name=pick]:checked", form).map((c) => c.value);
      window.location.assign(`/ui/compare?${kind}=${ids.join(",")}`);
    });
    update();
  }

  /* ---------------------------------------------------------------- live progress */

  function setProgress(root, p) {
    const runsDone = p.succeeded + p.failed + p.failed_resource + p.cancelled;
    const bar = $(".bar span", root);
    if (bar) bar.style.width = `${p.points_total ? (100 * p.points_done) / p.points_total : 0}%`;
    const runs = $("[data-runs]", root), points = $("[data-points]", root);
    if (runs) runs.textContent = `${runsDone}/${p.runs_total}`;
    if (points) points.textContent = `${p.points_done}/${p.points_total}`;
  }

  function setState(node, state) {
    if (!node) return;
    node.textContent = state;
    node.className = `state state-${state}`;
  }

  function poll(fn, ms) {
    let timer = null;
    const tick = async () => {
      let again = false;
      try { again = await fn(); } catch (err) { again = true; }
      if (again) timer = setTimeout(tick, ms);
    };
    timer = setTimeout(tick, ms);
    return () => clearTimeout(timer);
  }

  /* ---------------------------------------------------------------- pages */

  function studiesPage() {
    const table = $("#studies");
    if (!table) return;
    sortable(table);
    const form = $("form[data-compare]");
    if (form) picker(form, "studies");
    poll(async () => {
      const live = $$("tr[data-study][data-terminal=false]", table);
      if (!live.length) return false;
      const ids = live.map((r) => r.dataset.study).join(",");
      const answer = await fetch(`/ui/studies/progress.json?ids=${ids}`, { headers: { Accept: "application/json" } });
      if (!answer.ok) return answer.status !== 401;
      const progress = await answer.json();
      live.forEach((row) => {
        const p = progress[row.dataset.study];
        if (!p) return;
        setState($("[data-state]", row), p.state);
        setProgress(row, p.progress);
        row.dataset.terminal = String(p.terminal);
      });
      return true;
    }, 2000);
  }

  function studyPage() {
    const data = readData();
    const table = $("#runs");
    const select = $("#color-by");
    const started = performance.now();
    const visibleRuns = () => {
      const shown = new Set($$("#runs-body tr").filter((r) => !r.hidden).map((r) => r.dataset.run));
      return data.runs.filter((r) => shown.has(r.id));
    };
    const redraw = () => drawOverlays(data, visibleRuns(), select ? select.value : "__index");
    sortable(table);
    const refilter = filterable(table, $("#run-filter"), redraw);
    picker($("form[data-compare=runs]"), "runs");
    if (select) select.addEventListener("change", redraw);
    Promise.all([redraw(), ...(data.analyses || []).map(drawKv)]).then(() => markReady(started));
    const head = $(".head[data-live-url]");
    if (head.dataset.terminal === "true") return;
    poll(async () => {
      const answer = await fetch(head.dataset.liveUrl, { headers: { Accept: "application/json" } });
      if (!answer.ok) return answer.status !== 401;
      const live = await answer.json();
      setState($("[data-state]", head), live.state);
      setProgress(head, live.progress);
      const checked = new Set($$("#runs-body input[name=pick]:checked").map((c) => c.value));
      $("#runs-body").innerHTML = live.runs_body;
      $$("#runs-body input[name=pick]").forEach((c) => { c.checked = checked.has(c.value); });
      data.runs = live.plot_data.runs;
      applySort(table);
      refilter();
      redraw();
      if (live.terminal) {
        const cancel = $("#cancel");
        if (cancel) cancel.closest("form").remove();
        const finished = $("[data-finished]");
        if (finished) finished.textContent = live.finished;
      }
      return !live.terminal;
    }, 2000);
  }

  function drawHistory(data, k) {
    const h = data.histories[k];
    const url = `${data.history_url}?direction=${encodeURIComponent(h.direction)}&point=${h.point}&pair=${h.pair}`;
    return fetch(url, { headers: { Accept: "application/json" } })
      .then((r) => r.json())
      .then((d) => {
        const deg = d.roll_angle_rad.map((a) => (a * 180) / Math.PI);
        const kn = (xs) => xs.map((f) => f / 1e3);
        return Plotly.react($("#plot-history"), [
          { x: deg, y: kn(d.force_n), type: "scatter", mode: "lines", name: "dynamic",
            line: { color: PALETTE[0] },
            hovertemplate: "%{x:.2f}°: %{y:.4g} kN<extra>dynamic</extra>" },
          { x: deg, y: kn(d.quasi_static_force_n), type: "scatter", mode: "lines",
            name: "quasi-static (LTCA)", line: { color: PALETTE[1], dash: "dash" },
            hovertemplate: "%{x:.2f}°: %{y:.4g} kN<extra>quasi-static</extra>" },
        ], {
          title: { text: `${data.title}: tooth pair ${d.pair} at ${d.mesh_frequency_hz.toFixed(0)} Hz (${d.direction})`, font: { size: 14 } },
          height: 360, margin: { l: 64, r: 16, t: 44, b: 48 },
          xaxis: { title: { text: "pinion roll angle from engagement start (deg)" } },
          yaxis: { title: { text: "tooth-pair force (kN)" }, rangemode: "tozero" },
        }, CONFIG);
      });
  }

  function runPage() {
    const data = readData();
    const started = performance.now();
    const work = [(data.analyses || []).map(drawKv)].flat();
    if ($("#overlay")) work.push(drawOverlays(data, data.runs, "__index"));
    const pick = $("#history-pick");
    if (pick && data.histories.length) {
      pick.addEventListener("change", () => drawHistory(data, Number(pick.value)));
      work.push(drawHistory(data, 0));
    }
    Promise.all(work).then(() => markReady(started));
  }

  function comparePage() {
    const data = readData();
    const started = performance.now();
    const only = $("#only-differences");
    if (only) {
      only.addEventListener("change", () => {
        $("#comparison").classList.toggle("only-differences", only.checked);
      });
    }
    if ($("#overlay")) drawOverlays(data, data.runs, null).then(() => markReady(started));
  }

  const PAGES = { studies: studiesPage, study: studyPage, run: runPage, compare: comparePage };
  document.addEventListener("DOMContentLoaded", () => {
    const page = PAGES[document.body.dataset.page];
    if (page) page();
  });
  return { parseFilter, viridis };
})();
