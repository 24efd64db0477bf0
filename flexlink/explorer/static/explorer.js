// The explorer's page: the form built from /api/fields, one request per change (Task 2 first, then the
// tracker), the outputs with their exact values in data-value, the plots, the arm, the URL and the exports.
//
// Every change gets the next sequence number; an answer to an older one is never drawn, and the server
// drops the jobs it supersedes. A bad value leaves the last good result on screen and shows the server's
// message (the command line's) beside its field.
"use strict";

(function () {
  const byTestId = id => document.querySelector(`[data-testid="${CSS.escape(id)}"]`);
  const state = {
    meta: null, fields: {}, client: randomId(), seq: 0, requested: null, applied: {},
    view: {task2: null, tracking: null}, charts: {}, arm: null, changes: {},
  };

  // When each change started and when its results were on screen (the frame after their drawing), in ms
  // of performance.now(): what benchmarks/bench_explorer.py reads.
  function painted(seq, stage) {
    requestAnimationFrame(() => { if (state.changes[seq]) state.changes[seq][stage] = performance.now(); });
  }

  function randomId() {
    const bytes = new Uint8Array(8);
    crypto.getRandomValues(bytes);
    return Array.from(bytes, b => b.toString(16).padStart(2, "0")).join("");
  }

  // A result: uint32 n, n bytes of JSON, then the float32 time series that result.arrays places.
  function unframe(buffer) {
    const n = new DataView(buffer).getUint32(0, true);
    const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n)));
    const arrays = {};
    for (const [name, [offset, count]] of Object.entries(head.result.arrays || {})) {
      arrays[name] = new Float32Array(buffer, 4 + n + 4 * offset, count);
    }
    head.arrays = arrays;
    return head;
  }

  async function post(url, body) {
    const response = await fetch(url, {method: "POST", headers: {"Content-Type": "application/json"},
                                       body: JSON.stringify(body)});
    let data;
    try {
      const framed = (response.headers.get("Content-Type") || "").startsWith("application/octet-stream");
      data = framed ? unframe(await response.arrayBuffer()) : await response.json();
    } catch (err) {
      data = {error: {message: "HTTP " + response.status}};
    }
    return {status: response.status, data};
  }

  // ---- the form ------------------------------------------------------------------------------------

  function buildForm(meta) {
    const form = document.getElementById("settings");
    form.addEventListener("submit", event => event.preventDefault());
    for (const group of meta.groups) {
      const set = document.createElement("fieldset");
      const legend = document.createElement("legend");
      legend.textContent = group;
      set.appendChild(legend);
      for (const field of meta.fields.filter(f => f.group === group)) set.appendChild(fieldRow(field, meta));
      form.appendChild(set);
    }
  }

  function fieldRow(field, meta) {
    const row = document.createElement("div");
    row.className = "field";
    const label = document.createElement("label");
    label.htmlFor = "f-" + field.key;
    label.textContent = field.label;
    label.title = field.key + ": " + field.help + (field.flag ? " (" + field.flag + ")" : " (TOML files)");
    const input = field.choices.length ? choiceInput(field, meta) : document.createElement("input");
    if (!field.choices.length) {
      input.type = "text";
      input.placeholder = field.default;
      input.spellcheck = false;
    }
    input.id = "f-" + field.key;
    input.name = field.key;
    input.dataset.testid = field.key;
    input.title = label.title;
    input.addEventListener("change", () => apply());
    input.addEventListener("keydown", event => { if (event.key === "Enter") apply(); });
    const error = document.createElement("div");
    error.className = "error";
    error.dataset.testid = "error:" + field.key;
    error.hidden = true;
    row.append(label, input, error);
    state.fields[field.key] = {spec: field, input, error, row};
    return row;
  }

  function choiceInput(field, meta) {
    const select = document.createElement("select");
    const labels = {};
    if (field.key === "tracker") for (const t of meta.trackers) labels[t.name] = t.label;
    for (const choice of field.choices) {
      const option = document.createElement("option");
      option.value = choice;
      option.textContent = labels[choice] || choice;
      select.appendChild(option);
    }
    select.value = field.default;
    return select;
  }

  function collect() {
    const out = {};
    for (const [key, {spec, input}] of Object.entries(state.fields)) {
      const value = input.value.trim();
      if (spec.choices.length ? value !== spec.default : value !== "") out[key] = value;
    }
    return out;
  }

  function fill(settings) {
    for (const [key, {spec, input}] of Object.entries(state.fields)) {
      input.value = key in settings ? settings[key] : (spec.choices.length ? spec.default : "");
    }
  }

  function showError(error) {
    clearErrors();
    const field = error.field && state.fields[error.field];
    if (field) {
      field.error.textContent = error.message;
      field.error.hidden = false;
      field.input.setAttribute("aria-invalid", "true");
      field.row.classList.add("invalid");
      field.row.closest("fieldset").classList.add("has-error");
    } else {
      message(error.message, "error");
    }
  }

  function clearErrors() {
    for (const {input, error, row} of Object.values(state.fields)) {
      error.hidden = true;
      error.textContent = "";
      input.removeAttribute("aria-invalid");
      row.classList.remove("invalid");
    }
    for (const set of document.querySelectorAll("fieldset.has-error")) set.classList.remove("has-error");
    message("", "error");
  }

  function message(text, kind) {
    let line = document.querySelector(`#messages [data-kind="${kind}"]`);
    if (!line) {
      line = document.createElement("p");
      line.dataset.kind = kind;
      line.dataset.testid = "message-" + kind;
      document.getElementById("messages").appendChild(line);
    }
    line.textContent = text;
    line.hidden = !text;
  }

  function placeholders(values, tracker) {
    for (const [key, {spec, input, row}] of Object.entries(state.fields)) {
      if (!spec.choices.length && key in values) input.placeholder = values[key];
      const task = state.meta.trackers.find(t => t.name === tracker).task;
      row.classList.toggle("unused", !spec.tasks.includes(task) && !spec.tasks.includes("task2"));
    }
  }

  // ---- a change ------------------------------------------------------------------------------------

  function setBusy(on) {
    document.body.dataset.busy = on ? "true" : "false";
    document.getElementById("busy").textContent = on ? "computing…" : "";
  }

  // Whether the change from the last good settings can change Task 2's result (else only the tracker runs).
  function touchesTask2(settings) {
    if (!state.view.task2) return true;
    const keys = new Set([...Object.keys(settings), ...Object.keys(state.applied)]);
    return [...keys].some(k => settings[k] !== state.applied[k] && state.fields[k].spec.tasks.includes("task2"));
  }

  function apply(force) {
    const settings = collect();
    const text = JSON.stringify(settings);
    if (!force && text === state.requested) return;
    state.requested = text;
    const seq = ++state.seq;
    state.changes[seq] = {start: performance.now()};
    delete state.changes[seq - 50];
    document.body.dataset.seq = String(seq);
    setBusy(true);
    const body = {settings, client: state.client, seq};
    const current = () => seq === state.seq;
    const tracking = () => post("/api/solve", {...body, stage: "tracking"}).then(reply => {
      if (current() && accepted(reply, settings, seq)) drawTracking(reply.data, seq);
    });
    let work;
    if (force || touchesTask2(settings)) {
      work = post("/api/solve", {...body, stage: "task2"}).then(answer => {
        if (!current() || !accepted(answer, settings, seq)) return null;
        drawTask2(answer.data, seq);
        return tracking();
      });
    } else {
      for (const id of ["errors", "torque"]) state.charts[id].setPending(true);
      work = tracking();
    }
    work.catch(err => {
      if (!current()) return;
      message("the explorer's server does not answer (" + err.message + ")", "error");
      state.changes[seq].error = performance.now();
    }).finally(() => {
      if (current()) setBusy(false);
    });
  }

  function accepted(answer, settings, seq) {
    if (answer.status === 200) {
      clearErrors();
      state.applied = settings;
      const query = new URLSearchParams(settings).toString();
      history.replaceState(null, "", query ? "?" + query : location.pathname);
      return true;
    }
    if (answer.status === 409) return false;  // a newer change of this page superseded it
    showError((answer.data && answer.data.error) || {message: "HTTP " + answer.status});
    for (const chart of Object.values(state.charts)) chart.setPending(false);
    if (state.changes[seq]) state.changes[seq].error = performance.now();
    return false;
  }

  // ---- outputs -------------------------------------------------------------------------------------

  function output(id, value, text, seq, bad) {
    const el = byTestId(id);
    el.dataset.value = value === null || value === undefined ? "" : String(value);
    el.dataset.seq = String(seq);
    el.textContent = text;
    el.classList.toggle("bad", !!bad);
  }

  function number(value, digits) {
    if (typeof value === "string") return value;  // "nan", "inf"
    if (value === 0) return "0";
    const a = Math.abs(value);
    return a >= 1e5 || a < 1e-3 ? value.toExponential(2) : String(parseFloat(value.toPrecision(digits || 4)));
  }

  function drawTask2(data, seq) {
    const r = data.result;
    const view = {r, a: data.arrays, seq, tracker: data.tracker};
    const previous = state.view.tracking;
    state.view.task2 = view;
    if (previous && previous.r.nominal !== r.fingerprint) state.view.tracking = null;
    const good = r.status === "converged";
    output("J", r.J, typeof r.J === "number" ? r.J.toFixed(6) : r.J, seq, !good);
    output("iterations", r.iterations, String(r.iterations), seq, !good);
    output("status", r.status, r.status, seq, !good);
    output("solve-ms", r.solve_ms, number(r.solve_ms, 3) + " ms" + (data.cached ? " (cached)" : ""), seq);
    message(good ? "" : r.title + ": " + r.status + ": " + r.message, "task2");
    placeholders(data.values, data.tracker);
    for (const id of ["errors", "torque"]) state.charts[id].setPending(true);
    drawCharts();
    painted(seq, "task2");
  }

  function drawTracking(data, seq) {
    const r = data.result;
    placeholders(data.values, data.tracker);
    const view = {r, a: r.arrays ? data.arrays : null, seq};
    state.view.tracking = view;
    const ran = view.a !== null;
    const ok = r.status === "settled";
    output("tracking-status", r.status, r.status.replace("_", " "), seq, !ok);
    output("max-error", ran ? r.max_error : "", ran ? number(r.max_error) : "—", seq);
    output("tail-error", ran ? r.tail_error : "", ran ? number(r.tail_error) : "—", seq, ran && !ok);
    const bounded = ran && r.bounds !== null;
    output("violation", ran ? r.violation : "", !ran ? "—" : bounded ? number(r.violation) + " N m" : "no bounds",
           seq, bounded && r.violation > 0);
    const line = ran ? r.label + ": " + r.line + (r.qp_steps !== undefined ? ", " + r.qp_steps + " QP steps" : "")
      : r.label + ": " + r.message;
    document.getElementById("tracking-line").textContent = line;
    message(ran ? (r.warning || "") : r.label + ": " + r.message, "tracking");
    for (const id of ["errors", "torque"]) state.charts[id].setPending(false);
    drawCharts();
    painted(seq, "tracking");
  }

  // ---- plots and the arm ---------------------------------------------------------------------------

  const CHARTS = [
    {id: "positions", title: "Positions and torque: the optimum against the reference", rows: [0, 1, "u"],
     time: true},
    {id: "velocities", title: "Velocities", rows: [2, 3], time: true},
    {id: "cost", title: "Newton: the cost over the iterations", xlabel: "iteration"},
    {id: "errors", title: "Tracking error (log scale)", time: true},
    {id: "torque", title: "Torque of the closed loop, its bounds and where they are active", time: true},
  ];

  function buildCharts(meta) {
    const labels = meta.labels;
    const panels = {
      positions: [{label: labels.states[0]}, {label: labels.states[1]}, {label: labels.torque}],
      velocities: [{label: labels.states[2]}, {label: labels.states[3]}],
      cost: [{label: "J", log: true}, {label: "J − J*", log: true}],
      errors: [{label: labels.error_norm, log: true}],
      torque: [{label: labels.torque}],
    };
    const parent = document.getElementById("plots");
    for (const spec of CHARTS) {
      const chart = new window.FlexChart(parent, {...spec, panels: panels[spec.id]});
      chart.button.addEventListener("click", () => download(chart.png(), spec.id + ".png"));
      state.charts[spec.id] = chart;
    }
  }

  function line(y, dt, style, label, extra) {
    return {y, x0: 0, dx: dt, color: state.meta.styles[style], label, ...(extra || {})};
  }

  function drawCharts() {
    const n = state.view.task2, c = state.view.tracking;
    if (!n) return;
    const dt = n.r.dt, cl = c && c.a;
    const REF = {dash: [6, 4], width: 1.2}, THIN = {width: 1.1};
    // the closed loop below, the optimum over it, the reference dashed on top (as in the figures)
    const statePanel = i => ({series: [
      ...(cl ? [line(cl["x" + i], dt, "actual", "closed loop", THIN)] : []),
      line(n.a["x" + i], dt, "optimal", "optimal", {width: 1.4}),
      line(n.a["ref" + i], dt, "reference", "reference", REF)]});
    state.charts.positions.set({panels: [statePanel(0), statePanel(1), {series: [
      ...(cl ? [line(cl.u, dt, "actual", "closed loop", THIN)] : []),
      line(n.a.u, dt, "optimal", "optimal", {width: 1.4}), line(n.a.u_ref, dt, "reference", "reference", REF)]}]});
    state.charts.velocities.set({panels: [statePanel(2), statePanel(3)]});
    const iterations = n.r.cost.map((_, i) => i);
    state.charts.cost.set({xrange: [0, Math.max(1, iterations.length - 1)], note: "J* = " + n.r.J, panels: [
      {series: [{x: iterations, y: n.r.cost, color: state.meta.styles.optimal, markers: true, label: "J"}]},
      {series: [{x: iterations.slice(0, -1), y: n.r.gap, color: state.meta.styles.optimal, markers: true,
                 label: "J − J*"}]}]});
    drawTrackingCharts(n, c, dt);
    state.arm.set({dt, N: n.r.N, reach: n.r.reach, label: c ? c.r.label : "", missing: c ? "not run" : "computing…",
      cl: cl ? {
      elbow_x: cl.cl_elbow_x, elbow_y: cl.cl_elbow_y, tip_x: cl.cl_tip_x, tip_y: cl.cl_tip_y} : null,
      opt: {elbow_x: n.a.opt_elbow_x, elbow_y: n.a.opt_elbow_y, tip_x: n.a.opt_tip_x, tip_y: n.a.opt_tip_y}});
  }

  function drawTrackingCharts(n, c, dt) {
    const T = (n.r.N - 1) * dt;
    const xrange = [0, T];
    if (!c || !c.a) {
      const note = c ? "not run: " + c.r.status : "closed loop: computing…";
      state.charts.errors.set({xrange, note, panels: [{series: []}]});
      state.charts.torque.set({xrange, note, panels: [{series: [line(n.a.u, dt, "optimal", "optimal")]}]});
      return;
    }
    const r = c.r, a = c.a, styles = state.meta.styles;
    const bound = {color: styles.bound, dash: [2, 3], width: 1.3};
    const window = {a: T - r.settle_window, b: T, fill: "rgba(0,0,0,0.06)", label: "settle window"};
    state.charts.errors.set({xrange, panels: [{bands: [window], series: [
      ...(a.e_cmp ? [line(a.e_cmp, dt, "tvlqr", "TV-LQR, same weights, no bounds", {width: 1.1})] : []),
      line(a.e, dt, "actual", r.label)],
      hlines: [{y: r.settle_tol, ...bound, label: "settle_tol = " + r.settle_tol}]}]});
    const bounds = r.bounds || r.config_bounds;
    const label = r.bounds ? "bounds" : "MPC bounds (not applied)";
    const active = r.active.map(([x0, x1], i) => ({a: x0, b: x1, label: i === 0 ? "bound active" : undefined}));
    state.charts.torque.set({xrange, panels: [{bands: active, series: [
      ...(a.u_cmp ? [line(a.u_cmp, dt, "tvlqr", "TV-LQR, no bounds", {width: 1.0})] : []),
      line(n.a.u, dt, "nominal", "optimal", {dash: [6, 4], width: 1.2}),
      line(a.u_cmd, dt, "actual", r.label + ", commanded")],
      hlines: bounds.map((b, i) => ({y: b, ...bound, label: i === 0 ? label : undefined}))}]});
  }

  function cursor(t) {
    for (const spec of CHARTS) if (spec.time) state.charts[spec.id].cursor(t);
  }

  // ---- exports -------------------------------------------------------------------------------------

  function download(url, name) {
    const link = document.createElement("a");
    link.href = url;
    link.download = name;
    document.body.appendChild(link);
    link.click();
    link.remove();
  }

  async function exportToml() {
    const response = await fetch("/api/toml", {method: "POST", headers: {"Content-Type": "application/json"},
                                              body: JSON.stringify({settings: state.applied})});
    if (!response.ok) { message("export failed: HTTP " + response.status, "error"); return; }
    const name = /filename="([^"]+)"/.exec(response.headers.get("Content-Disposition") || "");
    const url = URL.createObjectURL(await response.blob());
    download(url, name ? name[1] : "flexlink.toml");
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  }

  function pngs() {
    const out = {arm: state.arm.png()};
    for (const [id, chart] of Object.entries(state.charts)) out[id] = chart.png();
    return out;
  }

  // ---- start ---------------------------------------------------------------------------------------

  async function start() {
    const response = await fetch("/api/fields");
    state.meta = await response.json();
    buildForm(state.meta);
    buildCharts(state.meta);
    const controls = {play: byTestId("play"), scrubber: byTestId("scrubber"), speed: byTestId("speed"),
                      time: byTestId("time")};
    state.arm = new window.FlexArm(byTestId("arm"), controls, state.meta.styles, cursor);
    byTestId("export-toml").addEventListener("click", exportToml);
    byTestId("export-png").addEventListener("click", () => {
      for (const [id, url] of Object.entries(pngs())) download(url, id + ".png");
    });
    const settings = {};
    for (const [key, value] of new URLSearchParams(location.search)) if (key in state.fields) settings[key] = value;
    fill(settings);
    apply(true);
  }

  window.explorer = {state, pngs, apply, stats: () => state.arm.stats};
  start().catch(err => message("the page could not start: " + err.message, "error"));
})();
