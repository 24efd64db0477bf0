// A small canvas chart for the explorer: stacked panels that share the x axis, linear or log y, lines with
// markers or dashes, horizontal lines, shaded x intervals, a legend, and a vertical time cursor drawn on an
// overlay canvas, so that moving it never redraws the data. Everything, title and legend included, is drawn
// on the base canvas, which is what a PNG export holds.
"use strict";

(function () {
  const FONT = "12px system-ui, -apple-system, 'Segoe UI', sans-serif";
  const TITLE_FONT = "600 13px system-ui, -apple-system, 'Segoe UI', sans-serif";
  const M = {left: 66, right: 14, title: 22, legend: 18, gap: 12, bottom: 32};
  const PANEL_HEIGHT = 120;

  function niceStep(span, count) {
    const raw = span / Math.max(count, 1);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const f = raw / mag;
    return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * mag;
  }

  function linearTicks(lo, hi, count) {
    const step = niceStep(hi - lo, count);
    const ticks = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
      ticks.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return ticks;
  }

  function logTicks(lo, hi) {
    const a = Math.floor(Math.log10(lo)), b = Math.ceil(Math.log10(hi));
    const every = Math.max(1, Math.ceil((b - a) / 5));
    const ticks = [];
    for (let e = a; e <= b; e += every) ticks.push(Math.pow(10, e));
    return ticks;
  }

  function tickLabel(v, log) {
    if (log) {
      const e = Math.round(Math.log10(v));
      return e === 0 ? "1" : e === 1 ? "10" : "1e" + e;
    }
    if (v === 0) return "0";
    const a = Math.abs(v);
    if (a >= 1e5 || a < 1e-3) return v.toExponential(0);
    return String(parseFloat(v.toPrecision(4)));
  }

  function usable(v, log) {
    return Number.isFinite(v) && (!log || v > 0);
  }

  function xOf(series, i) {
    return series.x ? series.x[i] : series.x0 + i * series.dx;
  }

  function seriesRange(series, log, range) {
    const y = series.y;
    for (let i = 0; i < y.length; i++) {
      const v = y[i];
      if (usable(v, log)) {
        if (v < range[0]) range[0] = v;
        if (v > range[1]) range[1] = v;
      }
    }
  }

  function yRange(panel, log) {
    const range = [Infinity, -Infinity];
    for (const s of panel.series || []) seriesRange(s, log, range);
    for (const h of panel.hlines || []) if (usable(h.y, log)) seriesRange({y: [h.y]}, log, range);
    if (!(range[0] <= range[1])) return log ? [1e-3, 1] : [-1, 1];
    if (log) {
      const lo = Math.max(range[0], range[1] * 1e-16);
      return lo === range[1] ? [lo / 10, lo * 10] : [lo / 1.5, range[1] * 1.5];
    }
    const span = range[1] - range[0];
    const pad = span > 0 ? 0.06 * span : Math.max(Math.abs(range[0]) * 0.1, 1e-3);
    return [range[0] - pad, range[1] + pad];
  }

  function xRange(panels) {
    let lo = Infinity, hi = -Infinity;
    for (const p of panels) {
      for (const s of p.series || []) {
        if (!s.y.length) continue;
        lo = Math.min(lo, xOf(s, 0));
        hi = Math.max(hi, xOf(s, s.y.length - 1));
      }
    }
    return lo < hi ? [lo, hi] : [0, 1];
  }

  // The polyline of a series; more samples than twice the pixel columns are reduced to each column's
  // extremes, which keeps every peak.
  function tracePath(ctx, s, X, Y, log, columns) {
    const n = s.y.length;
    let pen = false;
    const point = (px, py) => {
      if (pen) ctx.lineTo(px, py); else { ctx.moveTo(px, py); pen = true; }
    };
    ctx.beginPath();
    if (n <= 2 * columns || s.markers) {
      for (let i = 0; i < n; i++) {
        const v = s.y[i];
        if (!usable(v, log)) { pen = false; continue; }
        point(X(xOf(s, i)), Y(v));
      }
      return;
    }
    let col = null, lo = 0, hi = 0, loFirst = true;
    const flush = () => {
      if (col === null) return;
      if (loFirst) { point(col, Y(lo)); point(col, Y(hi)); } else { point(col, Y(hi)); point(col, Y(lo)); }
    };
    for (let i = 0; i < n; i++) {
      const v = s.y[i];
      if (!usable(v, log)) { flush(); col = null; pen = false; continue; }
      const c = Math.round(X(xOf(s, i)));
      if (c !== col) { flush(); col = c; lo = hi = v; loFirst = true; continue; }
      if (v < lo) { lo = v; loFirst = false; }
      if (v > hi) { hi = v; }
    }
    flush();
  }

  class Chart {
    // spec: {id, title, panels: [{label, log}], xlabel, time}
    constructor(parent, spec) {
      this.spec = spec;
      this.data = {panels: spec.panels.map(() => ({series: []}))};
      this.cursorX = null;
      this.figure = document.createElement("figure");
      this.figure.className = "chart";
      this.figure.dataset.testid = "chart-" + spec.id;
      this.base = document.createElement("canvas");
      this.base.dataset.testid = "canvas-" + spec.id;
      this.overlay = document.createElement("canvas");
      this.overlay.className = "overlay";
      const stack = document.createElement("div");
      stack.className = "stack";
      stack.append(this.base, this.overlay);
      this.stack = stack;
      this.button = document.createElement("button");
      this.button.type = "button";
      this.button.textContent = "PNG";
      this.button.title = "download this plot as PNG";
      this.button.dataset.testid = "png-" + spec.id;
      this.figure.append(stack, this.button);
      parent.appendChild(this.figure);
      this.pending = false;
      new ResizeObserver(() => this.draw()).observe(stack);
    }

    set(data) {
      this.data = data;
      this.draw();
    }

    layout() {
      const width = Math.max(320, this.stack.clientWidth || 600);
      const n = this.spec.panels.length;
      const height = M.title + M.legend + n * PANEL_HEIGHT + (n - 1) * M.gap + M.bottom;
      return {width, height};
    }

    size(canvas, width, height) {
      const ratio = window.devicePixelRatio || 1;
      if (canvas.width !== Math.round(width * ratio) || canvas.height !== Math.round(height * ratio)) {
        canvas.width = Math.round(width * ratio);
        canvas.height = Math.round(height * ratio);
        canvas.style.width = width + "px";
        canvas.style.height = height + "px";
      }
      const ctx = canvas.getContext("2d");
      ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
      return ctx;
    }

    draw() {
      const {width, height} = this.layout();
      const ctx = this.size(this.base, width, height);
      this.size(this.overlay, width, height);
      ctx.fillStyle = "#fff";
      ctx.fillRect(0, 0, width, height);
      ctx.font = TITLE_FONT;
      ctx.fillStyle = "#222";
      ctx.textBaseline = "middle";
      ctx.fillText(this.spec.title, M.left, M.title / 2 + 2);
      this.drawLegend(ctx, width);
      const panels = this.data.panels;
      this.x = this.data.xrange || xRange(panels);
      this.frames = [];
      const top0 = M.title + M.legend;
      this.spec.panels.forEach((spec, i) => {
        const top = top0 + i * (PANEL_HEIGHT + M.gap);
        const frame = {left: M.left, right: width - M.right, top, bottom: top + PANEL_HEIGHT};
        this.frames.push(frame);
        this.drawPanel(ctx, spec, panels[i] || {series: []}, frame, i === this.spec.panels.length - 1);
      });
      if (this.data.note) {  // on the legend's row, at its right end
        ctx.font = FONT;
        ctx.fillStyle = "#555";
        ctx.textAlign = "right";
        ctx.fillText(this.data.note, width - M.right, M.title + M.legend / 2);
        ctx.textAlign = "left";
      }
      this.drawCursor();
    }

    drawLegend(ctx, width) {
      const seen = new Set();
      let x = M.left;
      ctx.font = FONT;
      for (const p of this.data.panels) {
        for (const item of [...(p.series || []), ...(p.hlines || []), ...(p.bands || [])]) {
          if (!item.label || seen.has(item.label)) continue;
          seen.add(item.label);
          const w = ctx.measureText(item.label).width + 34;
          if (x + w > width - M.right) break;
          const y = M.title + M.legend / 2;
          if (item.a !== undefined) {
            ctx.fillStyle = item.fill || "rgba(204,121,167,0.18)";
            ctx.fillRect(x, y - 5, 22, 10);
          } else {
            this.stroke(ctx, item);
            ctx.beginPath();
            ctx.moveTo(x, y);
            ctx.lineTo(x + 22, y);
            ctx.stroke();
            ctx.setLineDash([]);
          }
          ctx.fillStyle = "#333";
          ctx.fillText(item.label, x + 27, y);
          x += w;
        }
      }
    }

    stroke(ctx, item) {
      ctx.strokeStyle = item.color || "#000";
      ctx.lineWidth = item.width || 1.4;
      ctx.setLineDash(item.dash || []);
      ctx.globalAlpha = item.alpha || 1;
    }

    drawPanel(ctx, spec, panel, f, last) {
      const log = !!spec.log;
      const [y0, y1] = yRange(panel, log);
      const [x0, x1] = this.x;
      const w = f.right - f.left, h = f.bottom - f.top;
      const X = v => f.left + (v - x0) / (x1 - x0) * w;
      const Y = log ? v => f.bottom - (Math.log10(v) - Math.log10(y0)) / (Math.log10(y1) - Math.log10(y0)) * h
        : v => f.bottom - (v - y0) / (y1 - y0) * h;
      for (const band of panel.bands || []) {
        ctx.fillStyle = band.fill || "rgba(204,121,167,0.18)";
        const a = Math.max(f.left, X(band.a)), b = Math.min(f.right, X(band.b));
        if (b > a) ctx.fillRect(a, f.top, Math.max(b - a, 1), h);
      }
      this.drawGrid(ctx, f, X, Y, log, [y0, y1], last);
      ctx.save();
      ctx.beginPath();
      ctx.rect(f.left, f.top, w, h);
      ctx.clip();
      for (const line of panel.hlines || []) {
        if (!usable(line.y, log)) continue;
        this.stroke(ctx, line);
        ctx.beginPath();
        ctx.moveTo(f.left, Y(line.y));
        ctx.lineTo(f.right, Y(line.y));
        ctx.stroke();
      }
      for (const s of panel.series || []) this.drawSeries(ctx, s, X, Y, log, w);
      ctx.restore();
      ctx.setLineDash([]);
      ctx.globalAlpha = 1;
      ctx.strokeStyle = "#999";
      ctx.lineWidth = 1;
      ctx.strokeRect(f.left + 0.5, f.top + 0.5, w, h);
      ctx.save();
      ctx.translate(14, (f.top + f.bottom) / 2);
      ctx.rotate(-Math.PI / 2);
      ctx.textAlign = "center";
      ctx.fillStyle = "#333";
      ctx.font = FONT;
      ctx.fillText(spec.label, 0, 0);
      ctx.restore();
    }

    drawSeries(ctx, s, X, Y, log, columns) {
      this.stroke(ctx, s);
      tracePath(ctx, s, X, Y, log, columns);
      ctx.stroke();
      if (s.markers) {
        ctx.fillStyle = s.color;
        for (let i = 0; i < s.y.length; i++) {
          if (!usable(s.y[i], log)) continue;
          ctx.beginPath();
          ctx.arc(X(xOf(s, i)), Y(s.y[i]), 2.6, 0, 2 * Math.PI);
          ctx.fill();
        }
      }
      ctx.setLineDash([]);
      ctx.globalAlpha = 1;
    }

    drawGrid(ctx, f, X, Y, log, yr, last) {
      ctx.font = FONT;
      ctx.lineWidth = 1;
      ctx.strokeStyle = "rgba(0,0,0,0.09)";
      ctx.fillStyle = "#444";
      ctx.textAlign = "right";
      const yt = log ? logTicks(yr[0], yr[1]) : linearTicks(yr[0], yr[1], 4);
      for (const v of yt) {
        const y = Y(v);
        if (y < f.top - 0.5 || y > f.bottom + 0.5) continue;
        ctx.beginPath(); ctx.moveTo(f.left, y); ctx.lineTo(f.right, y); ctx.stroke();
        ctx.fillText(tickLabel(v, log), f.left - 5, y);
      }
      ctx.textAlign = "center";
      const integer = this.spec.xlabel === "iteration";
      const xt = linearTicks(this.x[0], this.x[1], 8).filter(v => !integer || Number.isInteger(v));
      for (const v of xt) {
        const x = X(v);
        ctx.beginPath(); ctx.moveTo(x, f.top); ctx.lineTo(x, f.bottom); ctx.stroke();
        if (last) ctx.fillText(tickLabel(v, false), x, f.bottom + 11);
      }
      if (last) ctx.fillText(this.spec.xlabel || "t [s]", (f.left + f.right) / 2, f.bottom + 25);
      ctx.textAlign = "left";
    }

    cursor(x) {
      this.cursorX = x;
      this.drawCursor();
    }

    drawCursor() {
      const ctx = this.overlay.getContext("2d");
      const ratio = window.devicePixelRatio || 1;
      ctx.setTransform(1, 0, 0, 1, 0, 0);
      ctx.clearRect(0, 0, this.overlay.width, this.overlay.height);
      if (this.cursorX === null || !this.frames || !this.frames.length) return;
      const f = this.frames[0], g = this.frames[this.frames.length - 1];
      const [x0, x1] = this.x;
      if (this.cursorX < x0 || this.cursorX > x1) return;
      const x = Math.round((f.left + (this.cursorX - x0) / (x1 - x0) * (f.right - f.left)) * ratio) + 0.5;
      ctx.strokeStyle = "rgba(20,20,20,0.75)";
      ctx.lineWidth = Math.max(1, ratio);
      ctx.beginPath();
      ctx.moveTo(x, f.top * ratio);
      ctx.lineTo(x, g.bottom * ratio);
      ctx.stroke();
    }

    png() {
      return this.base.toDataURL("image/png");
    }

    setPending(on) {
      this.figure.classList.toggle("pending", on);
    }
  }

  window.FlexChart = Chart;
})();
