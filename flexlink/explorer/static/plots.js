// The explorer's plots, drawn by uPlot (static/uPlot.iife.min.js, vendored: static/VENDOR.txt).
//
// A Plot is a figure: a title with its PNG button, one or more panels (a uPlot each) that share the x
// axis, and a note. Every panel has drag to zoom and double-click to reset, a legend that reads out every
// series at the cursor and hides or shows one on a click, log axes where asked, bands (intervals shaded
// under the series, each a legend entry of its own) and a time cursor that the animation moves without
// redrawing the data. The container carries data-testid "plot-NAME" and its current x range in data-xmin
// and data-xmax.
//
// The plots of one `group` (the time plots share one) move their cursors together (uPlot's sync) and zoom
// together: a zoom redraws the panel that took it at once, then the other panels of the group on screen,
// as many a frame as fit in BUDGET_MS, and those off screen when they come into view (Plot.onScale), so
// that no frame redraws them all.
"use strict";

(function () {
  const FONT = "12px system-ui, -apple-system, 'Segoe UI', sans-serif";
  const AXIS_FONT = "11px system-ui, -apple-system, 'Segoe UI', sans-serif";

  function fmt(v) {
    if (v === null || v === undefined || Number.isNaN(v)) return "—";
    if (!Number.isFinite(v)) return String(v);
    if (v === 0) return "0";
    const a = Math.abs(v);
    return a >= 1e5 || a < 1e-3 ? v.toExponential(3) : String(parseFloat(v.toPrecision(5)));
  }

  // Tick labels; on a log axis only at powers of ten, every `step`-th of them (`step` 1 unless crowded).
  function tick(v, log, step) {
    if (log) {
      const e = Math.round(Math.log10(v));
      if (Math.abs(Math.log10(v) - e) > 1e-9 || e % (step || 1) !== 0) return "";
      return e === 0 ? "1" : e === 1 ? "10" : "1e" + e;
    }
    if (v === 0) return "0";
    const a = Math.abs(v);
    return a >= 1e5 || a < 1e-3 ? v.toExponential(0) : String(parseFloat(v.toPrecision(4)));
  }

  // On a log axis: label (and grid) every `step`-th power of ten, so that labels are 15 px apart at least.
  function decadeStep(u, splits) {
    const decades = splits.filter(v => tick(v, true) !== "").length;
    return Math.max(1, Math.ceil(decades * 15 / Math.max(1, u.bbox.height / devicePixelRatio)));
  }

  // The splits of a log axis kept for its labels, ticks and grid lines (the others null).
  const decades = (u, splits) => splits.map(v => tick(v, true, decadeStep(u, splits)) ? v : null);

  // A series' values for uPlot: the typed array itself when every value can be drawn, else an Array with
  // null where a value is not finite (or not positive on a log axis), which uPlot leaves as a gap.
  const cleaned = [new WeakMap(), new WeakMap()];  // by array: a series is drawn again on a pin, an overlay...
  function clean(values, log) {
    const memo = cleaned[log ? 1 : 0];
    if (typeof values === "object" && memo.has(values)) return memo.get(values);
    const out = clean1(values, log);
    if (typeof values === "object") memo.set(values, out);
    return out;
  }

  function clean1(values, log) {
    const n = values.length;
    let ok = true;
    for (let i = 0; i < n; i++) {
      const v = values[i];
      if (!(Number.isFinite(v) && (!log || v > 0))) { ok = false; break; }
    }
    if (ok) return values;
    const out = new Array(n);
    for (let i = 0; i < n; i++) {
      const v = values[i];
      out[i] = v !== null && Number.isFinite(v) && (!log || v > 0) ? v : null;
    }
    return out;
  }

  const nulls = {};
  function empty(n) {
    if (!nulls[n]) nulls[n] = new Array(n).fill(null);
    return nulls[n];
  }

  function constant(n, y) {
    return new Float64Array(n).fill(y);
  }

  // The width of a y axis: its longest tick label, measured in the axis font.
  let measurer = null;
  function axisSize(u, values, axisIdx, cycleNum) {
    const axis = u.axes[axisIdx];
    if (cycleNum > 1) return axis._size;
    if (!measurer) measurer = document.createElement("canvas").getContext("2d");
    measurer.font = AXIS_FONT;
    let width = 0;
    for (const v of values || []) width = Math.max(width, measurer.measureText(v).width);
    return Math.max(60, Math.ceil(width) + 10 + 8 + (axis.label ? 18 : 0));
  }

  // The group's plots share the cursor, not the drag: a zoom is passed on by Plot.onScale.
  const onlyCursor = type => type !== "mousedown" && type !== "mouseup" && type !== "dblclick";

  // Bands under the series: `u.flexBands` [{series index, color, intervals: [[a, b], ...], line}].
  function drawBands(u) {
    const {ctx, bbox} = u;
    ctx.save();
    ctx.beginPath();
    ctx.rect(bbox.left, bbox.top, bbox.width, bbox.height);
    ctx.clip();
    for (const band of u.flexBands || []) {
      if (!u.series[band.index].show) continue;
      ctx.fillStyle = band.color;
      ctx.strokeStyle = band.color;
      for (const [a, b] of band.intervals) {
        const x0 = u.valToPos(a, "x", true), x1 = u.valToPos(b, "x", true);
        if (band.line) {
          ctx.lineWidth = 2 * devicePixelRatio;
          ctx.beginPath();
          ctx.moveTo(x0, bbox.top);
          ctx.lineTo(x0, bbox.top + bbox.height);
          ctx.stroke();
        } else {
          ctx.fillRect(x0, bbox.top, Math.max(1, x1 - x0), bbox.height);
        }
      }
    }
    ctx.restore();
  }

  const groups = {};  // group -> the Plots in it
  const queue = [];  // panels waiting to follow a zoom: [plot, panel, range]
  const frames = [];  // ms of the zooms' work in each frame (benchmarks/bench_explorer.py reads them)
  const BUDGET_MS = 8;  // of a frame's time that the panels following a zoom may take
  let pumping = false;

  function pump() {
    const t0 = performance.now();
    while (queue.length && performance.now() - t0 < BUDGET_MS) {
      const [plot, panel, range] = queue.shift();
      panel.u.batch(() => panel.u.setScale("x", range));
      if (panel === plot.panels[0]) plot.mark();
    }
    frames.push(performance.now() - t0);
    pumping = queue.length > 0;
    if (pumping) requestAnimationFrame(pump);
  }

  function follow(plot, panels, range) {
    for (const panel of panels) {
      const i = queue.findIndex(([, p]) => p === panel);
      if (i >= 0) queue.splice(i, 1);  // the newest zoom wins
      queue.push([plot, panel, range]);
    }
    if (!pumping) {
      pumping = true;
      requestAnimationFrame(pump);
    }
  }

  class Plot {
    // parent: the element it goes into; spec: {id, title, group (sync key, or null), xlabel, panels:
    // [{ylabel, log, height}], onPng(plot)}
    constructor(parent, spec) {
      this.spec = spec;
      this.panels = [];
      this.shape = null;
      this.root = document.createElement("figure");
      this.root.className = "plot";
      this.root.dataset.testid = "plot-" + spec.id;
      const head = document.createElement("div");
      head.className = "plot-head";
      this.title = document.createElement("h3");
      this.title.className = "plot-title";
      this.title.textContent = spec.title;
      this.button = document.createElement("button");
      this.button.type = "button";
      this.button.textContent = "PNG";
      this.button.title = "this plot as a PNG file";
      this.button.dataset.testid = "png-" + spec.id;
      head.append(this.title, this.button);
      this.body = document.createElement("div");
      this.body.className = "plot-body";
      this.note = document.createElement("p");
      this.note.className = "plot-note";
      this.note.dataset.testid = "note-" + spec.id;
      this.root.append(head, this.note, this.body);
      parent.appendChild(this.root);
      this.waiting("computing…");
      new ResizeObserver(() => this.resize()).observe(this.body);
      this.visible = true;
      this.pending = null;  // the x range to show when it comes into view
      new IntersectionObserver(entries => {
        this.visible = entries[entries.length - 1].isIntersecting;
        if (this.visible && this.pending) this.catchUp();
        if (this.visible && this.time !== undefined) this.cursor(this.time);
      }).observe(this.root);
      if (spec.group) (groups[spec.group] = groups[spec.group] || new Set()).add(this);
    }

    waiting(text) {
      this.note.textContent = text || "";
      this.note.hidden = !text;
    }

    setPending(on) {
      this.root.classList.toggle("pending", !!on);
    }

    width() {
      return Math.max(200, Math.floor(this.body.clientWidth));
    }

    resize() {
      const w = this.width();
      for (const p of this.panels) if (Math.abs(p.u.width - w) > 1) p.u.setSize({width: w, height: p.height});
    }

    // data: {x: array, panels: [{series: [{label, color, width, dash, values, points, fill, hline}], bands:
    // [{label, color, intervals, line}]}], note}
    set(data) {
      this.waiting(data.note || "");
      const shape = JSON.stringify(data.panels.map(p => [
        (p.series || []).map(s => [s.label, s.color, s.dash || null, s.width || 1.4, !!s.points, s.fill || null]),
        (p.bands || []).map(b => [b.label, b.color, !!b.line])]));
      const zoom = this.zoomed();
      if (shape !== this.shape || !this.panels.length) {
        this.build(data);
        this.shape = shape;
      } else {
        this.panels.forEach((p, i) => this.update(p, data.panels[i], data.x));
      }
      if (zoom) for (const p of this.panels) p.u.setScale("x", zoom);
      this.setPending(false);
      this.mark();
    }

    zoomed() {
      const u = this.panels.length && this.panels[0].u;
      if (!u || !u.data[0].length) return null;
      const x = u.data[0], {min, max} = u.scales.x;
      return min > x[0] + 1e-9 || max < x[x.length - 1] - 1e-9 ? {min, max} : null;
    }

    data(panel, spec, x) {
      const n = x.length;
      const series = (panel.series || []).map(s => s.hline !== undefined ? constant(n, s.hline) : clean(s.values, spec.log));
      return [x, ...series, ...(panel.bands || []).map(() => empty(n))];
    }

    update(p, panel, x) {
      p.u.flexBands = this.bands(panel);
      p.entries = this.entries(panel);
      p.u.setData(this.data(panel, p.spec, x));
    }

    bands(panel) {
      const first = 1 + (panel.series || []).length;
      return (panel.bands || []).map((b, i) => ({index: first + i, color: b.color, intervals: b.intervals,
                                                line: !!b.line}));
    }

    build(data) {
      for (const p of this.panels) p.u.destroy();
      this.body.textContent = "";
      this.panels = data.panels.map((panel, i) => {
        const spec = this.spec.panels[i];
        const last = i === data.panels.length - 1;
        const el = document.createElement("div");
        el.className = "panel";
        el.dataset.testid = "panel-" + this.spec.id + "-" + i;
        this.body.appendChild(el);
        const height = spec.height || 170;
        const u = new uPlot(this.options(panel, spec, last, height, data), this.data(panel, spec, data.x), el);
        u.flexBands = this.bands(panel);
        const cursor = document.createElement("div");
        cursor.className = "time-cursor";
        cursor.hidden = true;
        u.over.appendChild(cursor);
        this.seekOnClick(u);
        this.zoomOnUse(u, el);
        return {u, spec, el, height, cursor, entries: this.entries(panel)};
      });
      if (this.time !== undefined) this.cursor(this.time);
    }

    // A click that is not a drag moves the animation to its time (spec.onSeek).
    seekOnClick(u) {
      if (!this.spec.onSeek) return;
      let down = null;
      u.over.addEventListener("mousedown", e => { down = e.clientX; });
      u.over.addEventListener("click", e => {
        if (down !== null && Math.abs(e.clientX - down) < 3) {
          this.spec.onSeek(u.posToVal(e.clientX - u.over.getBoundingClientRect().left, "x"));
        }
        down = null;
      });
    }

    // The legend's entries [{label, color}], in the order of the panel's uPlot series (after x).
    entries(panel) {
      return [...(panel.series || []).map(s => ({label: s.label, color: s.color})),
              ...(panel.bands || []).map(b => ({label: b.label, color: b.color}))];
    }

    options(panel, spec, last, height, data) {
      const series = [{label: this.spec.xlabel, value: (u, v) => fmt(v)}];
      for (const s of panel.series || []) {
        series.push({label: s.label, stroke: s.color, width: s.width || 1.4, dash: s.dash, fill: s.fill,
                     spanGaps: !!s.spanGaps, points: {show: !!s.points, size: 5, fill: s.color},
                     paths: s.stepped ? uPlot.paths.stepped({align: 1}) : undefined,
                     value: (u, v) => fmt(v)});
      }
      for (const b of panel.bands || []) {
        series.push({label: b.label, stroke: b.color, fill: b.color, width: 0, points: {show: false},
                     value: () => b.line || b.intervals.length === 1 ? "" : b.intervals.length + " intervals"});
      }
      const log = !!spec.log;
      return {
        width: this.width(), height, series, legend: {live: true},
        scales: {x: {time: false, range: this.spec.xrange}, y: log ? {distr: 3, log: 10} : {}},
        axes: [{font: AXIS_FONT, label: last ? this.spec.xlabel : null, labelFont: FONT, size: last ? 40 : 24,
                values: this.spec.xvalues || ((u, vals) => vals.map(v => tick(v, false)))},
               {font: AXIS_FONT, label: spec.ylabel, labelFont: FONT, size: axisSize,
                values: (u, vals) => vals.map(v => tick(v, log, log ? decadeStep(u, vals) : 1)),
                filter: log ? decades : undefined, grid: log ? {filter: decades} : {},
                ticks: log ? {filter: decades} : {}}],
        cursor: {sync: this.spec.group ? {key: this.spec.group, setSeries: false, filters: {pub: onlyCursor, sub: () => true}}
                 : undefined,
                 drag: {x: true, y: false, setScale: true}, points: {size: 6}},
        hooks: {drawClear: [drawBands], setScale: [(u, key) => { if (key === "x") this.onScale(u); }]},
      };
    }

    // A zoom that the user makes on the panel `u` (a drag, or a double-click) marks it, before uPlot acts
    // (capture listeners on its element), so that the scale it then sets is passed on to the others.
    zoomOnUse(u, el) {
      const mark = () => { u.flexUser = performance.now(); };
      el.addEventListener("mousedown", mark, true);
      el.addEventListener("dblclick", mark, true);
      el.addEventListener("click", () => { u.flexUser = 0; });
      el.addEventListener("dblclick", () => { u.flexUser = 0; });
    }

    onScale(u) {
      this.mark();
      if (!u.flexUser) return;
      u.flexUser = 0;
      const range = {min: u.scales.x.min, max: u.scales.x.max};
      follow(this, this.panels.filter(p => p.u !== u), range);
      for (const other of this.spec.group ? groups[this.spec.group] : []) {
        if (other === this || !other.panels.length) continue;
        other.root.dataset.xmin = String(range.min);
        other.root.dataset.xmax = String(range.max);
        if (other.visible) follow(other, other.panels, range);
        else other.pending = range;
      }
    }

    // Show the x range that a zoom of the group left while the plot was off screen.
    catchUp() {
      const range = this.pending;
      this.pending = null;
      if (range) follow(this, this.panels, range);
    }

    // The container's data-xmin and data-xmax: the x range now shown.
    mark() {
      const u = this.panels.length && this.panels[0].u;
      if (!u) return;
      this.root.dataset.xmin = String(u.scales.x.min);
      this.root.dataset.xmax = String(u.scales.x.max);
    }

    // The animation's time: a line on every panel, moved without redrawing the data.
    cursor(t) {
      this.time = t;
      if (!this.visible) return;  // moved when it comes into view (catchUp) or at the next frame after
      for (const p of this.panels) {
        const {min, max} = p.u.scales.x;
        const inside = t !== null && t >= min && t <= max;
        if (p.cursor.hidden === inside) p.cursor.hidden = !inside;
        if (inside) p.cursor.style.transform = "translateX(" + Math.round(p.u.valToPos(t, "x")) + "px)";
      }
    }

    // The plot as one PNG: its title, its panels and their legends (the series shown).
    png() {
      const ratio = devicePixelRatio || 1;
      const canvases = this.panels.map(p => p.u.ctx.canvas);
      const width = Math.max(1, ...canvases.map(c => c.width));
      const rows = this.panels.map(p => p.entries.filter((e, i) => p.u.series[i + 1].show));
      const lineH = 16 * ratio;
      const legendH = rows.map(r => Math.ceil(r.length / 3) * lineH + 4 * ratio);
      const height = 26 * ratio + canvases.reduce((a, c, i) => a + c.height + legendH[i], 0);
      const out = document.createElement("canvas");
      out.width = width;
      out.height = Math.max(1, height);
      const ctx = out.getContext("2d");
      ctx.fillStyle = "#fff";
      ctx.fillRect(0, 0, out.width, out.height);
      ctx.fillStyle = "#1d1d1d";
      ctx.font = `600 ${13 * ratio}px system-ui, sans-serif`;
      ctx.textBaseline = "middle";
      ctx.fillText(this.spec.title, 8 * ratio, 13 * ratio);
      let y = 26 * ratio;
      canvases.forEach((c, i) => {
        ctx.drawImage(c, 0, y);
        y += c.height;
        ctx.font = `${11 * ratio}px system-ui, sans-serif`;
        rows[i].forEach((s, j) => {
          const x = 8 * ratio + (j % 3) * width / 3, yy = y + Math.floor(j / 3) * lineH + lineH / 2;
          ctx.fillStyle = s.color;
          ctx.fillRect(x, yy - 4 * ratio, 14 * ratio, 8 * ratio);
          ctx.fillStyle = "#1d1d1d";
          ctx.fillText(String(s.label), x + 18 * ratio, yy);
        });
        y += legendH[i];
      });
      return out.toDataURL("image/png");
    }
  }

  window.FlexPlots = {Plot, fmt, clean, frames};
})();
