// What each plot of the explorer draws, from the results on the page: the current run, the trackers
// overlaid on it, and the pinned run as a faded ghost. Every series and every band has a legend entry.
//
// A run's series are sampled every dt from t = 0; the torques have one sample fewer than the states. A plot
// draws every series on one time grid: the current run's, lengthened to the pinned run's horizon when that
// is longer; a series of another dt (the pinned run's) is taken at the nearest sample.
"use strict";

(function () {
  const TIME_PLOTS = ["positions", "velocities", "error", "torque", "pulse"];

  function faded(color, alpha) {
    const m = /^#([0-9a-f]{2})([0-9a-f]{2})([0-9a-f]{2})$/i.exec(color || "");
    if (!m) return color;
    return `rgba(${parseInt(m[1], 16)},${parseInt(m[2], 16)},${parseInt(m[3], 16)},${alpha})`;
  }

  // The time grid of a plot: n samples of dt.
  function grid(dt, n) {
    const x = new Float64Array(n);
    for (let i = 0; i < n; i++) x[i] = i * dt;
    return x;
  }

  // `values` (sampled every `dt`) on the grid `g` ({x, dt}): itself when it already is, else at the
  // nearest sample, NaN outside its span.
  const missing = {};  // n -> a series of n NaN, shared (a series not computed yet)
  function on(values, dt, g) {
    const n = g.x.length;
    if (!values) return missing[n] || (missing[n] = new Float32Array(n).fill(NaN));
    if (values.length === n && Math.abs(dt - g.dt) < 1e-15) return values;
    const out = new Float32Array(n).fill(NaN);
    const ratio = g.dt / dt;
    for (let i = 0; i < n; i++) {
      const j = Math.round(i * ratio);
      if (j < values.length) out[i] = values[j];
    }
    return out;
  }

  class Views {
    constructor(state) {
      this.state = state;
    }

    style(name) {
      return this.state.meta.styles[name];
    }

    // The grid of the time plots: the current Task 2's, as long as the pinned run's when that is longer.
    timeGrid() {
      const n = this.state.view.task2.r, p = this.pinned("task2");
      const T = Math.max((n.N - 1) * n.dt, p ? (p.r.N - 1) * p.r.dt : 0);
      const key = n.dt + ":" + T;
      if (!this.cache || this.cache.key !== key) {
        this.cache = {key, g: {x: grid(n.dt, Math.round(T / n.dt) + 1), dt: n.dt}};
      }
      return this.cache.g;
    }

    pinned(stage) {
      const p = this.state.pinned;
      return p && p[stage] && p[stage].a ? p[stage] : null;
    }

    // The trackers overlaid: [{name, r, a, color}] of those that ran.
    overlays() {
      const out = [];
      for (const [name, view] of Object.entries(this.state.view.overlays)) {
        if (view && view.a && name !== this.state.tracker) {
          out.push({...view, color: this.style(view.r.style) || "#777"});
        }
      }
      return out;
    }

    line(values, dt, g, label, color, extra) {
      return {values: on(values, dt, g), label, color, width: 1.4, ...(extra || {})};
    }

    // One state (i) or the torque ("u") of every run: closed loop, optimum, reference, overlays, pinned.
    statePanel(i, g) {
      const n = this.state.view.task2, c = this.state.view.tracking, dt = n.r.dt;
      const name = i === "u" ? "u" : "x" + i, ref = i === "u" ? "u_ref" : "ref" + i;
      const cl = c && c.a ? c : null;
      // the closed loop's series stays while its result is computed (empty), so that the plot keeps its shape
      const label = cl ? cl.r.label : this.trackerLabel();
      const series = [this.line(cl ? cl.a[name] : null, dt, g, "closed loop, " + label, this.style("actual"),
                                {width: 1.1})];
      series.push(this.line(n.a[name], dt, g, "optimal", this.style("optimal"), {width: 1.6}));
      series.push(this.line(n.a[ref], dt, g, "reference", this.style("reference"), {dash: [6, 4], width: 1.2}));
      for (const o of this.overlays()) series.push(this.line(o.a[name], dt, g, o.r.label, o.color, {width: 1.1}));
      const p = this.pinned("task2"), pc = this.pinned("tracking");
      if (p) series.push(this.line(p.a[name], p.r.dt, g, "pinned: optimal", faded(this.style("optimal"), 0.4),
                                   {width: 2.4}));
      if (pc) series.push(this.line(pc.a[name], p ? p.r.dt : dt, g, "pinned: closed loop",
                                    faded(this.style("actual"), 0.4), {width: 2.4}));
      return {series};
    }

    trackerLabel() {
      const name = this.state.form.settings().tracker || this.state.meta.default_tracker;
      return this.state.meta.trackers.find(t => t.name === name).label;
    }

    positions() {
      const g = this.timeGrid();
      return {x: g.x, panels: [this.statePanel(0, g), this.statePanel(1, g), this.statePanel("u", g)]};
    }

    velocities() {
      const g = this.timeGrid();
      return {x: g.x, panels: [this.statePanel(2, g), this.statePanel(3, g)]};
    }

    cost() {
      const n = this.state.view.task2.r, p = this.pinned("task2");
      const count = Math.max(n.cost.length, p ? p.r.cost.length : 0);
      const x = grid(1, count), g = {x, dt: 1};
      const values = list => Float64Array.from(list, v => typeof v === "number" ? v : NaN);
      const series = [
        this.line(values(n.cost), 1, g, "J", this.style("optimal"), {points: true}),
        this.line(values(n.gap), 1, g, "J − J*", this.style("tvlqr"), {points: true}),
      ];
      if (p) series.push(this.line(values(p.r.cost), 1, g, "pinned: J", faded(this.style("optimal"), 0.4),
                                   {points: true, width: 2.4}));
      return {x, panels: [{series}], note: "J is a sum over the N = " + n.N + " samples: it grows about as 1/dt"};
    }

    // The tracker's error, or a note when it did not run.
    error() {
      const g = this.timeGrid(), n = this.state.view.task2.r, c = this.state.view.tracking;
      if (!c || !c.a) return {x: g.x, panels: [{series: []}], note: c ? "not run: " + c.r.message : "computing…"};
      const r = c.r, a = c.a, dt = n.dt, T = (n.N - 1) * dt;
      const series = [];
      if (a.e_cmp) series.push(this.line(a.e_cmp, dt, g, "TV-LQR, the MPC's weights, no bounds", this.style("tvlqr"),
                                         {width: 1.1}));
      series.push(this.line(a.e, dt, g, r.label, this.style("actual")));
      for (const o of this.overlays()) series.push(this.line(o.a.e, dt, g, o.r.label, o.color, {width: 1.1}));
      const pc = this.pinned("tracking"), p = this.pinned("task2");
      if (pc) series.push(this.line(pc.a.e, p ? p.r.dt : dt, g, "pinned: " + pc.r.label, faded(this.style("actual"), 0.4),
                                    {width: 2.4}));
      series.push({hline: r.settle_tol, label: "settle_tol = " + r.settle_tol, color: this.style("bound"),
                   dash: [2, 3], width: 1.3});
      const bands = [{label: "settle window, last " + r.settle_window + " s", color: "rgba(0,0,0,0.07)",
                      intervals: [[Math.max(0, T - r.settle_window), T]]}];
      return {x: g.x, panels: [{series, bands}]};
    }

    torque() {
      const g = this.timeGrid(), n = this.state.view.task2, c = this.state.view.tracking, dt = n.r.dt;
      const optimal = this.line(n.a.u, dt, g, "optimal (nominal)", this.style("nominal"), {dash: [6, 4], width: 1.2});
      if (!c || !c.a) return {x: g.x, panels: [{series: [optimal]}], note: c ? "not run: " + c.r.message : "computing…"};
      const r = c.r, a = c.a;
      const series = [];
      if (a.u_cmp) series.push(this.line(a.u_cmp, dt, g, "TV-LQR, no bounds", this.style("tvlqr"), {width: 1.0}));
      series.push(optimal, this.line(a.u_cmd, dt, g, r.label + ", commanded", this.style("actual")));
      for (const o of this.overlays()) series.push(this.line(o.a.u_cmd, dt, g, o.r.label, o.color, {width: 1.1}));
      const pc = this.pinned("tracking"), p = this.pinned("task2");
      if (pc) series.push(this.line(pc.a.u_cmd, p ? p.r.dt : dt, g, "pinned: " + pc.r.label,
                                    faded(this.style("actual"), 0.4), {width: 2.4}));
      const bounds = r.bounds || r.config_bounds;
      const what = r.bounds ? "bound" : "MPC bound (not applied)";
      series.push({hline: bounds[0], label: "lower " + what + " " + bounds[0] + " N m", color: this.style("bound"),
                   dash: [2, 3], width: 1.3});
      series.push({hline: bounds[1], label: "upper " + what + " " + bounds[1] + " N m", color: this.style("bound"),
                   dash: [2, 3], width: 1.3});
      const bands = r.bounds ? [{label: "a bound active", color: faded(this.style("bound"), 0.14), intervals: r.active}]
        : [];
      return {x: g.x, panels: [{series, bands}]};
    }

    // Task 1: both cases against the step reference (their own time axis).
    task1() {
      const v = this.state.view.task1;
      if (!v || !v.a) return null;
      const dt = v.r.dt, [main, compare] = v.r.cases;
      const n = Math.max(main.N, compare.N), g = {x: grid(dt, n), dt};
      const ref = {dash: [6, 4], width: 1.1};
      const colors = [this.style("optimal"), this.style("actual")];
      const panel = key => ({series: v.r.cases.flatMap((c, i) => [
        this.line(v.a[c.name + "_" + key], dt, g, `${c.name === "main" ? "main" : "comparison"}, T = ${c.T} s`, colors[i]),
        ...(key === "u" ? [] : [this.line(v.a[c.name + "_ref" + key.slice(1)], dt, g,
                                          `step reference, T = ${c.T} s`, faded(colors[i], 0.6), ref)])])});
      return {x: g.x, panels: [panel("x0"), panel("x1"), panel("u")]};
    }

    // The trials: a histogram of each controller's largest error over the last window, on a log axis.
    trials() {
      const v = this.state.view.trials;
      if (!v || !v.a) return null;
      const tails = v.r.controllers.map((c, i) => Array.from(v.a["tail" + i]).filter(e => Number.isFinite(e) && e > 0));
      const all = tails.flat();
      const lo = Math.floor(Math.log10(Math.min(v.r.settle_tol, ...all)) * 2) / 2;
      const hi = Math.ceil(Math.log10(Math.max(v.r.settle_tol * 10, ...all)) * 2) / 2 + 0.5;
      const bins = Math.max(1, Math.round((hi - lo) * 4));
      const x = Float64Array.from({length: bins + 1}, (_, i) => lo + i * (hi - lo) / bins);
      const colors = v.r.controllers.map(c => this.style(c.style) || "#777");
      const series = v.r.controllers.map((c, i) => {
        const counts = new Float64Array(bins + 1);
        for (const e of tails[i]) counts[Math.min(bins - 1, Math.floor((Math.log10(e) - lo) / (hi - lo) * bins))] += 1;
        const gone = c.diverged ? `, ${c.diverged} diverged (not drawn)` : "";
        return {values: counts, label: `${c.name}: ${Math.round(100 * c.success_rate)} % settled${gone}`,
                color: colors[i], fill: faded(colors[i], 0.25), stepped: true, width: 1.4};
      });
      const bands = [{label: "settle_tol = " + v.r.settle_tol, color: this.style("bound"), line: true,
                      intervals: [[Math.log10(v.r.settle_tol), Math.log10(v.r.settle_tol)]]}];
      return {x, panels: [{series, bands}]};
    }

    // The pulse scenario: every controller's error and torque, the pulse shaded.
    pulse() {
      const v = this.state.view.pulse;
      if (!v || !v.a) return null;
      const dt = v.r.dt, g = this.timeGrid();
      const color = run => this.style(run.style) || "#777";
      const band = [{label: "the pulse", color: "rgba(213,94,0,0.15)", intervals: [[v.r.start, v.r.start + v.r.duration]]}];
      return {x: g.x, panels: [
        {series: v.r.runs.map((run, i) => this.line(v.a["e" + i], dt, g, run.name, color(run))), bands: band},
        {series: v.r.runs.map((run, i) => this.line(v.a["u" + i], dt, g, run.name + ", commanded", color(run))),
         bands: band}]};
    }
  }

  window.FlexViews = {Views, TIME_PLOTS, faded};
})();
