// The explorer's page: the form (form.js), one request per stage of a change (Task 2 first, then the
// tracker, then the overlays and the extra views), the outputs with their exact values in data-value, a
// pinned run beside them, the plots (plots.js, views.js), the arm (arm.js), the history and the exports.
//
// Every change gets the next sequence number; an answer to an older one is never drawn, and the server
// drops the jobs it supersedes. A bad value leaves the last good result on screen and shows the server's
// message (the command line's) beside its field. Each applied change is a history entry: Back and Forward
// fill the fields from the address and take their results from the server's cache.
"use strict";

(function () {
  const byTestId = id => document.querySelector(`[data-testid="${CSS.escape(id)}"]`);
  const DIM_MS = 120;  // a change still computing after this long dims the plots it will redraw
  const OUTPUTS = ["J", "iterations", "status", "tracking-status", "max-error", "tail-error", "violation"];
  const state = {
    meta: null, form: null, client: randomId(), seq: 0, requested: null, applied: {}, extras: {overlay: [], show: []},
    tracker: null, view: {task2: null, tracking: null, overlays: {}, task1: null, trials: null, pulse: null},
    plots: {}, arm: null, changes: {}, pinned: null, views: null,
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

  // ---- the address: the settings, the overlays and the views switched on ----------------------------

  function query(settings, extras) {
    const q = new URLSearchParams(settings);
    if (extras.overlay.length) q.set("overlay", extras.overlay.join(","));
    if (extras.show.length) q.set("show", extras.show.join(","));
    const text = q.toString();
    return text ? "?" + text : location.pathname;
  }

  function fromAddress() {
    const settings = {}, extras = {overlay: [], show: []};
    for (const [key, value] of new URLSearchParams(location.search)) {
      if (key in state.form.fields) settings[key] = value;
      else if (key === "overlay" || key === "show") extras[key] = value.split(",").filter(Boolean);
    }
    return {settings, extras};
  }

  // ---- progress ------------------------------------------------------------------------------------

  function progress(text, kind) {
    const el = byTestId("progress");
    el.textContent = text;
    el.dataset.state = kind;
    document.body.dataset.busy = kind === "working" ? "true" : "false";
  }

  // What a change will compute, said while it is computed: the server's plan when the change may build a
  // new model's kernels (a parameter, dt, the method, the set; or the first load), else the stages' names.
  const MODEL = key => key === "set" || key === "dt" || key === "method" || key.startsWith("params.");
  const WORDS = {task2: "Task 2 (Newton)", tracking: "the tracker", task1: "Task 1", trials: "the trials",
                 pulse: "the pulse scenario"};

  // Returns a promise that the solves wait for: the plan is asked before them, so that it says what they
  // will do (a model that a solve has started to build is no longer new).
  function announce(seq, settings, stages, first) {
    const keys = new Set([...Object.keys(settings), ...Object.keys(state.applied)]);
    const model = first || [...keys].some(k => MODEL(k) && settings[k] !== state.applied[k]);
    progress("computing " + stages.map(s => WORDS[s]).join(", ") + "…", "working");
    if (!model) return Promise.resolve();
    return post("/api/plan", {settings, stages}).then(answer => {
      if (seq !== state.seq || answer.status !== 200) return;
      const steps = answer.data.steps;
      if (steps.length) progress((first ? "computing: " : "") + steps.join(", then ") + "…", "working");
    }).catch(() => {});
  }

  function finished(seq, cached) {
    if (!state.changes[seq]) return;
    for (const plot of Object.values(state.plots)) plot.setPending(false);
    const c = state.changes[seq];
    c.done = performance.now();
    if (c.error) return progress("", "done");  // refused: the message says why
    const ms = c.done - c.start;
    const took = ms >= 1000 ? (ms / 1000).toFixed(2) + " s" : Math.round(ms) + " ms";
    progress(cached ? "from the cache in " + took : "done in " + took, "done");
  }

  // ---- a change ------------------------------------------------------------------------------------

  // Whether the change from the last good settings can change Task 2's result (else only the tracker runs).
  function touchesTask2(settings) {
    if (!state.view.task2) return true;
    const keys = new Set([...Object.keys(settings), ...Object.keys(state.applied)]);
    return [...keys].some(k => settings[k] !== state.applied[k] && state.form.fields[k].spec.tasks.includes("task2"));
  }

  function stagesOf(settings, extras) {
    const extra = [];
    if (extras.show.includes("task1")) extra.push("task1");
    if (Number(settings["tracking.trials"] || 0) > 0) extra.push("trials");
    if (settings["tracking.pulse"] === "true") extra.push("pulse");
    return extra;
  }

  function apply(options) {
    const opts = {force: false, push: true, ...(options || {})};
    const settings = state.form.settings();
    const tracker = settings.tracker || state.meta.default_tracker;
    const extras = state.form.extras(tracker);
    const text = JSON.stringify([settings, extras]);
    if (!opts.force && text === state.requested) return;
    state.requested = text;
    const seq = ++state.seq;
    state.changes[seq] = {start: performance.now()};
    delete state.changes[seq - 50];
    document.body.dataset.seq = String(seq);
    const task2 = opts.force || touchesTask2(settings);
    const extra = stagesOf(settings, extras);
    const planned = announce(seq, settings, [...(task2 ? ["task2"] : []), "tracking", ...extra], !state.view.task2);
    // the stale plots are dimmed when the change takes longer than DIM_MS: a quick one redraws them without
    // a repaint of the whole page between (which, in software, takes the cores from the solve)
    setTimeout(() => {
      if (seq !== state.seq || state.changes[seq].done) return;
      for (const [id, plot] of Object.entries(state.plots)) {
        if (task2 || id !== "cost") plot.setPending(!(id in drawn));
      }
    }, DIM_MS);
    const drawn = state.changes[seq].drawn = {};
    const body = {settings, client: state.client, seq};
    const current = () => seq === state.seq;
    let cached = true;
    const ask = (stage, more) => post("/api/solve", {...body, ...(more || {}), stage}).then(answer => {
      if (answer.status === 200) cached = cached && answer.data.cached;
      if (!more && state.changes[seq]) state.changes[seq][stage + "_in"] = performance.now();  // answered
      return answer;
    });
    const rest = () => Promise.all([
      ...extras.overlay.map(name => ask("tracking", {settings: {...settings, tracker: name}})
        .then(a => current() && drawOverlay(name, a))),
      ...extra.map(stage => ask(stage).then(a => current() && drawExtra(stage, a, seq))),
    ]);
    const tracking = () => ask("tracking").then(answer => {
      if (!current()) return null;
      if (!accepted(answer, settings, extras, seq, opts.push, "tracking")) return null;
      drawTracking(answer.data, seq);
      state.extras = extras;
      clearUnused(extras, extra);
      return rest();
    });
    // the tracker is asked for once Task 2's plots are on screen: its solve then does not take the cores from
    // the page's drawing (a frame later, after the frame that drew them)
    const afterFrame = () => new Promise(r => requestAnimationFrame(() => setTimeout(r, 0)));
    const work = planned.then(() => !current() ? null : task2 ? ask("task2").then(answer => {
      if (!current() || !accepted(answer, settings, extras, seq, opts.push, "task2")) return null;
      drawTask2(answer.data, seq);
      return afterFrame().then(() => current() ? tracking() : null);
    }) : tracking());
    work.catch(err => {
      if (!current()) return;
      message("the explorer's server does not answer (" + err.message + ")", "error");
      state.changes[seq].error = performance.now();
    }).finally(() => {
      if (current()) finished(seq, cached);
    });
  }

  // Whether an answer is drawn: 200 yes (the address then holds its settings: a new history entry when
  // `push`), 409 (superseded) no, 422 for the tracker: drawn as a failure; else its error is shown.
  function accepted(answer, settings, extras, seq, push, stage) {
    if (answer.status === 200 || (answer.status === 422 && stage === "tracking")) {
      state.form.clearErrors(message);
      state.applied = settings;
      const url = query(settings, extras);
      if (url !== (location.search || location.pathname)) {
        if (push) history.pushState(null, "", url); else history.replaceState(null, "", url);
      }
      if (answer.status === 422) answer.data = failure(answer.data.error, settings);
      return true;
    }
    if (answer.status === 409) return false;
    state.form.showError((answer.data && answer.data.error) || {message: "HTTP " + answer.status}, message);
    for (const plot of Object.values(state.plots)) plot.setPending(false);
    if (state.changes[seq]) state.changes[seq].error = performance.now();
    progress("", "done");
    return false;
  }

  function failure(error, settings) {
    const name = settings.tracker || state.meta.default_tracker;
    const tracker = state.meta.trackers.find(t => t.name === name);
    return {result: {status: error.status || "failed", message: error.message, reason: error.message,
                     label: tracker.label, style: tracker.style}, arrays: null, tracker: name, values: null};
  }

  // ---- outputs -------------------------------------------------------------------------------------

  function number(value, digits) {
    if (typeof value === "string") return value;  // "nan", "inf"
    if (value === 0) return "0";
    const a = Math.abs(value);
    return a >= 1e5 || a < 1e-3 ? value.toExponential(2) : String(parseFloat(value.toPrecision(digits || 4)));
  }

  function output(id, value, text, seq, bad) {
    const el = byTestId(id);
    el.dataset.value = value === null || value === undefined ? "" : String(value);
    el.dataset.seq = String(seq);
    el.textContent = text;
    el.classList.toggle("bad", !!bad);
  }

  // The numbers the header shows of a run: {id: [value, text]}.
  function numbers(n, c) {
    const out = {};
    if (n) {
      out.J = [n.J, typeof n.J === "number" ? n.J.toFixed(6) : n.J];
      out.iterations = [n.iterations, String(n.iterations)];
      out.status = [n.status, n.status];
    }
    if (c) {
      const ran = c.max_error !== undefined;
      out["tracking-status"] = [c.status, c.status.replace("_", " ")];
      out["max-error"] = [ran ? c.max_error : "", ran ? number(c.max_error) : "—"];
      out["tail-error"] = [ran ? c.tail_error : "", ran ? number(c.tail_error) : "—"];
      const bounded = ran && c.bounds !== null && c.bounds !== undefined;
      out.violation = [ran ? c.violation : "", !ran ? "—" : bounded ? number(c.violation) + " N m" : "no bounds"];
    }
    return out;
  }

  // The pinned run's numbers under the current ones, with their differences.
  function drawPinned() {
    const p = state.pinned;
    document.body.classList.toggle("pinned", !!p);
    byTestId("unpin").disabled = !p;
    const now = numbers(state.view.task2 && state.view.task2.r, state.view.tracking && state.view.tracking.r);
    const then = p ? numbers(p.task2 && p.task2.r, p.tracking && p.tracking.r) : {};
    for (const id of OUTPUTS) {
      const el = byTestId("pinned-" + id);
      const [value, text] = then[id] || ["", ""];
      el.dataset.value = value === null || value === undefined ? "" : String(value);
      const delta = typeof value === "number" && now[id] && typeof now[id][0] === "number" ? now[id][0] - value : null;
      el.dataset.delta = delta === null ? "" : String(delta);
      el.textContent = !p ? "" : "pin " + text + (delta !== null && delta !== 0 ? "\nΔ " + (delta > 0 ? "+" : "") +
        number(delta) : "");
    }
  }

  function reason(id, text) {
    const el = byTestId(id);
    el.textContent = text || "";
    el.hidden = !text;
  }

  function drawTask2(data, seq) {
    const r = data.result;
    const previous = state.view.tracking;
    state.view.task2 = {r, a: data.arrays, seq};
    if (previous && previous.r.nominal !== r.fingerprint) state.view.tracking = null;
    const good = r.status === "converged";
    for (const [id, [value, text]] of Object.entries(numbers(r, null))) output(id, value, text, seq, !good);
    output("solve-ms", r.solve_ms, number(r.solve_ms, 3) + " ms" + (data.cached ? "\n(cached)" : ""), seq);
    byTestId("J-samples").textContent = "Σ over " + r.N + " samples";
    reason("status-reason", good ? "" : "Task 2: " + r.status + ": " + r.reason);
    state.form.placeholders(data.values, data.tracker);
    drawPlots(["positions", "velocities", "cost"]);
    drawPulse();
    painted(seq, "task2");
  }

  function drawTracking(data, seq) {
    const r = data.result;
    if (data.values) state.form.placeholders(data.values, data.tracker);
    state.tracker = data.tracker;
    state.view.tracking = {r, a: r.arrays ? data.arrays : null, seq};
    for (const [id, [value, text]] of Object.entries(numbers(null, r))) {
      output(id, value, text, seq, id === "tracking-status" ? r.status !== "settled" : id === "tail-error" &&
             r.status !== "settled" && r.max_error !== undefined);
    }
    const ran = r.max_error !== undefined;
    byTestId("tracking-line").textContent = ran ? r.label + ": " + r.line +
      (r.qp_steps !== undefined ? ", " + r.qp_steps + " QP steps" : "") : r.label + ": " + r.message;
    reason("tracking-reason", r.status === "settled" ? "" : r.label + ": " + r.status.replace("_", " ") + ": " + r.reason);
    message(ran ? (r.sentence || "") : "", "tracking");
    drawPlots(["positions", "velocities", "error", "torque"]);
    drawPinned();
    painted(seq, "tracking");
  }

  function drawOverlay(name, answer) {
    state.view.overlays[name] = answer.status === 200 ? {r: answer.data.result, a: answer.data.arrays} : null;
    const error = answer.status === 200 ? "" : (answer.data && answer.data.error && answer.data.error.message) || "";
    message(error ? "overlay " + name + " not drawn: " + error : "", "overlay-" + name);
    drawPlots(["positions", "velocities", "error", "torque"]);
  }

  function drawExtra(stage, answer, seq) {
    const plot = extraPlot(stage);
    if (answer.status !== 200) {
      state.view[stage] = null;
      plot.waiting(stage + ": " + ((answer.data && answer.data.error && answer.data.error.message) || "HTTP " + answer.status));
      return;
    }
    state.view[stage] = {r: answer.data.result, a: answer.data.arrays, seq};
    plot.set(state.views[stage]());
    extraNumbers(stage, answer.data.result);
    painted(seq, stage);
  }

  function extraNumbers(stage, r) {
    const el = byTestId("summary-" + stage);
    if (!el) return;
    if (stage === "task1") {
      el.textContent = r.cases.map(c => `${c.title}: ${c.status}, ${c.iterations} iterations, J = ${c.J}` +
                                   (c.reason ? " (" + c.reason + ")" : "")).join("; ");
      el.dataset.value = JSON.stringify(r.cases.map(c => c.J));
    } else if (stage === "trials") {
      el.textContent = r.controllers.map(c => c.line).join("; ");
      el.dataset.value = JSON.stringify(r.controllers.map(c => c.success_rate));
    } else {
      el.textContent = r.label + ": " + r.runs.map(run => run.name + " " + run.status.replace("_", " ") +
                                                  (run.reason ? " (" + run.reason + ")" : "")).join("; ");
      el.dataset.value = JSON.stringify(r.runs.map(run => run.status));
    }
  }

  // The overlays and the extra views that the latest change does not ask for go.
  function clearUnused(extras, extra) {
    for (const name of Object.keys(state.view.overlays)) {
      if (!extras.overlay.includes(name)) delete state.view.overlays[name];
    }
    for (const stage of ["task1", "trials", "pulse"]) {
      if (!extra.includes(stage) && state.plots[stage]) {
        state.view[stage] = null;
        state.plots[stage].root.remove();
        delete state.plots[stage];
      }
    }
  }

  // ---- plots and the arm ---------------------------------------------------------------------------

  const X = "t [s]";
  const PLOTS = {
    positions: {title: "Positions and torque: closed loop, optimum and reference", group: "time", xlabel: X,
                panels: [{ylabel: "θ₁ [rad]"}, {ylabel: "θ₂ [rad]"}, {ylabel: "τ [N m]"}]},
    velocities: {title: "Velocities", group: "time", xlabel: X,
                 panels: [{ylabel: "dθ₁/dt [rad/s]"}, {ylabel: "dθ₂/dt [rad/s]"}]},
    cost: {title: "Newton: the cost J and J − J* over the iterations (log)", group: null, xlabel: "iteration",
           panels: [{ylabel: "J", log: true}]},
    error: {title: "Tracking error ‖x − x_opt‖∞ (log)", group: "time", xlabel: X,
            panels: [{ylabel: "‖e‖∞ [rad, rad/s]", log: true, height: 200}]},
    torque: {title: "Torque of the closed loop, its bounds, and where a bound is active", group: "time", xlabel: X,
             panels: [{ylabel: "τ [N m]", height: 200}]},
    task1: {title: "Task 1: the step reference, main case and comparison", group: "task1", xlabel: X,
            panels: [{ylabel: "θ₁ [rad]"}, {ylabel: "θ₂ [rad]"}, {ylabel: "τ [N m]"}]},
    trials: {title: "Robustness: each trial's largest error over the last window", group: null,
             xlabel: "error [rad, rad/s]", xvalues: (u, vals) => vals.map(v => Number.isInteger(v) ? "1e" + v : ""),
             panels: [{ylabel: "trials", height: 200}]},
    pulse: {title: "The pulse scenario: error (log) and torque of each controller", group: "time", xlabel: X,
            panels: [{ylabel: "‖e‖∞ [rad, rad/s]", log: true}, {ylabel: "τ [N m]"}]},
  };

  function makePlot(id, parent) {
    const seek = PLOTS[id].group === "time" ? {onSeek: t => state.arm.seek(t)} : {};
    const plot = new window.FlexPlots.Plot(parent, {id, ...PLOTS[id], ...seek});
    plot.button.addEventListener("click", () => download(plot.png(), id + ".png"));
    state.plots[id] = plot;
    if (["task1", "trials", "pulse"].includes(id)) {
      const summary = document.createElement("p");
      summary.className = "summary";
      summary.dataset.testid = "summary-" + id;
      plot.root.appendChild(summary);
    }
    return plot;
  }

  function extraPlot(stage) {
    return state.plots[stage] || makePlot(stage, document.getElementById("extras"));
  }

  function drawPlots(ids) {
    if (!state.view.task2) return;
    const change = state.changes[state.seq];
    for (const id of ids) {
      state.plots[id].set(state.views[id]());
      if (change && change.drawn) change.drawn[id] = true;
    }
    const n = state.view.task2, c = state.view.tracking, cl = c && c.a;
    state.arm.set({dt: n.r.dt, N: n.r.N, reach: n.r.reach, label: c ? c.r.label : "",
      missing: c ? "not run" : "computing…",
      cl: cl ? {elbow_x: cl.cl_elbow_x, elbow_y: cl.cl_elbow_y, tip_x: cl.cl_tip_x, tip_y: cl.cl_tip_y} : null,
      opt: {elbow_x: n.a.opt_elbow_x, elbow_y: n.a.opt_elbow_y, tip_x: n.a.opt_tip_x, tip_y: n.a.opt_tip_y}});
  }

  // The pulse plot depends on its own answer and the time plots' grid (Task 2's, or the pinned run's when
  // longer): redrawn when one of those changes, not with every tracker or overlay.
  function drawPulse() {
    if (state.plots.pulse && state.view.pulse) state.plots.pulse.set(state.views.pulse());
  }

  function cursor(t) {
    for (const id of window.FlexViews.TIME_PLOTS) if (state.plots[id]) state.plots[id].cursor(t);
  }

  // ---- pin, reset, exports -------------------------------------------------------------------------

  function pin() {
    const v = state.view;
    state.pinned = {task2: v.task2, tracking: v.tracking, settings: state.applied};
    drawPinned();
    drawPlots(["positions", "velocities", "cost", "error", "torque"]);
    drawPulse();
  }

  function unpin() {
    state.pinned = null;
    drawPinned();
    drawPlots(["positions", "velocities", "cost", "error", "torque"]);
    drawPulse();
  }

  function reset() {
    state.form.fill({}, {overlay: [], show: []});
    apply({push: true});
  }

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
    for (const [id, plot] of Object.entries(state.plots)) if (plot.panels.length) out[id] = plot.png();
    return out;
  }

  // ---- start ---------------------------------------------------------------------------------------

  function intro() {
    const panel = byTestId("intro");
    const closed = () => { try { return localStorage.getItem("flexlink.intro") === "closed"; } catch (e) { return false; } };
    const show = on => {
      panel.hidden = !on;
      try { localStorage.setItem("flexlink.intro", on ? "open" : "closed"); } catch (e) { /* private mode */ }
    };
    panel.hidden = closed();
    byTestId("intro-close").addEventListener("click", () => show(false));
    byTestId("help").addEventListener("click", () => show(panel.hidden));
  }

  async function start() {
    const response = await fetch("/api/fields");
    state.meta = await response.json();
    state.form = new window.FlexForm.Form(state.meta, () => apply());
    state.views = new window.FlexViews.Views(state);
    const main = document.getElementById("plots");
    for (const id of ["positions", "velocities", "error", "torque", "cost"]) makePlot(id, main);
    const controls = {play: byTestId("play"), scrubber: byTestId("scrubber"), speed: byTestId("speed"),
                      time: byTestId("time")};
    state.arm = new window.FlexArm(byTestId("arm"), controls, state.meta.styles, cursor);
    byTestId("export-toml").addEventListener("click", exportToml);
    byTestId("export-png").addEventListener("click", () => {
      for (const [id, url] of Object.entries(pngs())) download(url, id + ".png");
    });
    byTestId("pin").addEventListener("click", pin);
    byTestId("unpin").addEventListener("click", unpin);
    byTestId("reset").addEventListener("click", reset);
    byTestId("toggle-settings").addEventListener("click", () => document.body.classList.toggle("no-settings"));
    intro();
    window.addEventListener("popstate", () => {
      const {settings, extras} = fromAddress();
      state.form.fill(settings, extras);
      apply({push: false});
    });
    const {settings, extras} = fromAddress();
    state.form.fill(settings, extras);
    apply({force: true, push: false});
  }

  window.explorer = {state, pngs, apply, pin, unpin, reset, stats: () => state.arm.stats,
                     plots: () => state.plots};
  start().catch(err => message("the page could not start: " + err.message, "error"));
})();
