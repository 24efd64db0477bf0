// The arm, animated on a canvas: the closed loop (solid, with the trace of its tip) and the optimum as a
// dashed ghost, at the joint positions the server computed (dynamics.forward_kinematics). Play, pause, a
// time scrubber and a speed; while it plays, simulated time advances with wall-clock time times the speed,
// and every frame tells onTime(t), which moves the cursor on the plots.
"use strict";

(function () {
  const TRACE_S = 2.0;  // seconds of the tip's trace

  class Arm {
    constructor(canvas, controls, colors, onTime) {
      this.canvas = canvas;
      this.controls = controls;
      this.colors = colors;
      this.onTime = onTime;
      this.data = null;
      this.t = 0;
      this.playing = false;
      this.speed = 1;
      this.stats = {frames: 0, sim: 0, wall: 0};
      controls.play.addEventListener("click", () => (this.playing ? this.pause() : this.play()));
      controls.scrubber.addEventListener("input", () => {
        this.seek(Number(controls.scrubber.value) / Number(controls.scrubber.max) * this.duration());
      });
      controls.speed.addEventListener("change", () => { this.speed = Number(controls.speed.value); });
      this.tick = this.tick.bind(this);
    }

    // data: {dt, N, reach, opt: {elbow_x, elbow_y, tip_x, tip_y}, cl: the same or null, label}
    set(data) {
      this.data = data;
      this.t = Math.min(this.t, this.duration());
      this.draw();
    }

    duration() {
      return this.data ? (this.data.N - 1) * this.data.dt : 0;
    }

    play() {
      if (!this.data) return;
      this.playing = true;
      this.controls.play.textContent = "Pause";
      this.controls.play.dataset.state = "playing";
      this.last = null;
      this.stats = {frames: 0, sim: 0, wall: 0};
      requestAnimationFrame(this.tick);
    }

    pause() {
      this.playing = false;
      this.controls.play.textContent = "Play";
      this.controls.play.dataset.state = "paused";
    }

    seek(t) {
      this.t = Math.max(0, Math.min(t, this.duration()));
      this.draw();
    }

    tick(now) {
      if (!this.playing) return;
      if (this.last !== null) {
        const wall = (now - this.last) / 1000;
        const step = wall * this.speed;
        this.stats.wall += wall;
        this.stats.sim += step;
        this.t += step;
        if (this.t > this.duration()) this.t = 0;
      }
      this.last = now;
      this.draw();
      this.stats.frames += 1;
      requestAnimationFrame(this.tick);
    }

    sized() {
      const ratio = window.devicePixelRatio || 1;
      const css = this.canvas.clientWidth || 440;
      if (this.canvas.width !== Math.round(css * ratio)) {
        this.canvas.width = this.canvas.height = Math.round(css * ratio);
      }
      const ctx = this.canvas.getContext("2d");
      ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
      return [ctx, css];
    }

    draw() {
      const [ctx, size] = this.sized();
      ctx.fillStyle = "#fff";
      ctx.fillRect(0, 0, size, size);
      const d = this.data;
      const k = d ? Math.min(d.N - 1, Math.max(0, Math.round(this.t / d.dt))) : 0;
      const t = d ? k * d.dt : 0;
      this.updateControls(t);
      if (!d) return;
      const scale = size / 2 / (1.15 * d.reach);
      const P = (x, y) => [size / 2 + x * scale, size / 2 - y * scale];
      const width = Math.max(3, 0.07 * d.reach * scale);
      this.drawBase(ctx, P, d.reach, scale, width);
      if (d.cl) {
        this.drawTrace(ctx, P, d.cl, k, Math.round(TRACE_S / d.dt));
        this.drawLinks(ctx, P, d.cl, k, width, "solid");
      }
      this.drawLinks(ctx, P, d.opt, k, width, "ghost");  // over the closed loop, as in the GIF
      this.drawLabels(ctx, size, t, d);
      if (this.onTime) this.onTime(t);
    }

    updateControls(t) {
      const c = this.controls;
      const T = this.duration();
      if (document.activeElement !== c.scrubber) c.scrubber.value = T > 0 ? Math.round(t / T * c.scrubber.max) : 0;
      c.time.textContent = "t = " + t.toFixed(2) + " s";
      c.time.dataset.value = String(t);
    }

    drawBase(ctx, P, reach, scale, width) {
      const [cx, cy] = P(0, 0);
      ctx.strokeStyle = "rgba(0,0,0,0.12)";
      ctx.setLineDash([4, 4]);
      ctx.lineWidth = 1;
      ctx.beginPath();
      ctx.arc(cx, cy, reach * scale, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = "#555";
      ctx.fillRect(cx - 1.6 * width, cy - 0.5 * width, 3.2 * width, width);
    }

    drawLinks(ctx, P, arm, k, width, kind) {
      const pts = [P(0, 0), P(arm.elbow_x[k], arm.elbow_y[k]), P(arm.tip_x[k], arm.tip_y[k])];
      if (!pts.every(p => Number.isFinite(p[0]) && Number.isFinite(p[1]))) return;
      ctx.lineCap = "round";
      if (kind === "ghost") {
        ctx.strokeStyle = "rgba(0,114,178,0.22)";
        ctx.lineWidth = width;
        this.polyline(ctx, pts);
        ctx.strokeStyle = this.colors.optimal;
        ctx.lineWidth = 1.6;
        ctx.setLineDash([5, 4]);
        this.polyline(ctx, pts);
        ctx.setLineDash([]);
        return;
      }
      ctx.strokeStyle = "#6b2a00";
      ctx.lineWidth = width + 2;
      this.polyline(ctx, pts);
      ctx.strokeStyle = this.colors.actual;
      ctx.lineWidth = width;
      this.polyline(ctx, pts);
      for (const [x, y] of pts.slice(0, 2)) this.hub(ctx, x, y, 0.5 * width, "#eee", "#333");
      this.hub(ctx, pts[2][0], pts[2][1], 0.28 * width, "#6b2a00", "#6b2a00");
    }

    drawTrace(ctx, P, arm, k, length) {
      ctx.strokeStyle = this.colors.actual;
      ctx.globalAlpha = 0.6;
      ctx.lineWidth = 1;
      ctx.beginPath();
      let pen = false;
      for (let i = Math.max(0, k - length); i <= k; i++) {
        const [x, y] = P(arm.tip_x[i], arm.tip_y[i]);
        if (!Number.isFinite(x) || !Number.isFinite(y)) { pen = false; continue; }
        if (pen) ctx.lineTo(x, y); else { ctx.moveTo(x, y); pen = true; }
      }
      ctx.stroke();
      ctx.globalAlpha = 1;
    }

    polyline(ctx, pts) {
      ctx.beginPath();
      ctx.moveTo(pts[0][0], pts[0][1]);
      for (const p of pts.slice(1)) ctx.lineTo(p[0], p[1]);
      ctx.stroke();
    }

    hub(ctx, x, y, r, fill, edge) {
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.fillStyle = fill;
      ctx.fill();
      ctx.strokeStyle = edge;
      ctx.lineWidth = 1;
      ctx.stroke();
    }

    drawLabels(ctx, size, t, d) {
      ctx.font = "13px ui-monospace, monospace";
      ctx.fillStyle = "#222";
      ctx.textBaseline = "top";
      ctx.fillText("t = " + t.toFixed(2) + " s", 10, 10);
      ctx.font = "12px system-ui, sans-serif";
      const rows = [[this.colors.actual, d.cl ? "closed loop, " + d.label : "closed loop: " + d.missing],
                    [this.colors.optimal, "optimal (ghost)"]];
      rows.forEach(([color, text], i) => {
        const y = size - 40 + 18 * i;
        ctx.fillStyle = color;
        ctx.fillRect(10, y + 2, 16, 8);
        ctx.fillStyle = "#222";
        ctx.fillText(text, 32, y);
      });
      ctx.textBaseline = "alphabetic";
    }

    png() {
      return this.canvas.toDataURL("image/png");
    }
  }

  window.FlexArm = Arm;
})();
