// Plots: time series and histograms with the vendored uPlot (drag to zoom, double-click to reset,
// hover read-out in the legend); x–y tracks and box plots on a plain canvas (wheel to zoom, drag to
// pan, double-click to reset, hover read-out).

const uPlot = window.uPlot;

export const TARGET_COLOR = "#d62728"; // the target, the same red in every plot
export const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2"];

/** Colour of formation member `i` (0-based) in every plot: the palette without the target's red. */
export function memberColor(i) {
  const palette = COLORS.filter((c) => c !== TARGET_COLOR);
  return palette[i % palette.length];
}

function fmtNumber(v) {
  if (v == null || !Number.isFinite(v)) return "–";
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(3);
  return Number(v.toPrecision(4)).toString();
}

/**
 * Labels for axis ticks: the fewest digits that keep neighbouring labels distinct and each label
 * within 0.1 % of a tick step of its value (so 1.65, 1.65, 1.65 cannot happen); a shared
 * exponential form for very small or large magnitudes; "0" for a tick at zero.
 */
export function tickLabels(values) {
  const finite = values.filter(Number.isFinite);
  if (!finite.length) return values.map(() => "");
  let step = Infinity;
  for (let i = 1; i < finite.length; i++) step = Math.min(step, Math.abs(finite[i] - finite[i - 1]));
  const big = Math.max(...finite.map(Math.abs));
  if (!Number.isFinite(step) || step === 0) step = big || 1;
  const exp = big !== 0 && (big < 1e-3 || big >= 1e5);
  const near0 = (v) => Math.abs(v) < step * 1e-6;
  for (let p = 0; p <= 12; p++) {
    const labels = values.map((v) => (!Number.isFinite(v) ? "" : near0(v) ? "0" : exp ? v.toExponential(p) : v.toFixed(p)));
    const distinct = new Set(labels).size === labels.length;
    const close = values.every((v, i) => !Number.isFinite(v) || near0(v) || Math.abs(Number(labels[i]) - v) <= step * 1e-3);
    if (distinct && close) return labels.map((l) => l.replace("e+", "e"));
  }
  return values.map((v) => fmtNumber(v));
}

/** y range of a time series: a numerically zero signal is drawn flat at 0 in [−1, 1], a constant one
 * flat in a band of 0.1 % around it, anything else padded by uPlot. */
export function seriesRange(min, max) {
  if (!Number.isFinite(min) || !Number.isFinite(max)) return [-1, 1];
  const scale = Math.max(Math.abs(min), Math.abs(max));
  if (scale < 1e-12) return [-1, 1];
  if (max - min < 1e-9 * Math.max(1, scale)) {
    const mid = (min + max) / 2;
    const half = Math.max(Math.abs(mid) * 1e-3, 1e-12);
    return [mid - half, mid + half];
  }
  return uPlot.rangeNum(min, max, 0.1, true);
}

/** uPlot axis size that fits its longest tick label (no clipped minus signs, no label overlap). */
function axisSize(u, values, axisIdx, cycleNum) {
  const axis = u.axes[axisIdx];
  if (cycleNum > 1) return axis._size;
  let size = (axis.ticks && axis.ticks.size ? axis.ticks.size : 10) + (axis.gap || 5);
  const longest = (values || []).reduce((a, v) => (String(v).length > a.length ? String(v) : a), "");
  if (longest) {
    u.ctx.font = axis.font ? axis.font[0] : "12px system-ui";
    size += u.ctx.measureText(longest).width / (window.devicePixelRatio || 1);
  }
  return Math.ceil(size + 6);
}

/** Give every canvas under `container` a text alternative (role img, its plot's title and series). */
export function describeCanvases(container, text) {
  for (const c of container.querySelectorAll("canvas")) {
    c.setAttribute("role", "img");
    c.setAttribute("aria-label", text);
  }
}

/** Size a canvas to w × h CSS pixels at the screen's pixel density; its 2-D context and that density. */
function sizeCanvas(canvas, w, h) {
  const dpr = window.devicePixelRatio || 1;
  canvas.width = w * dpr;
  canvas.height = h * dpr;
  canvas.style.width = `${w}px`;
  canvas.style.height = `${h}px`;
  return { ctx: canvas.getContext("2d"), dpr };
}

function widthOf(el) {
  return Math.max(260, Math.floor(el.clientWidth || el.parentElement?.clientWidth || 480));
}

const plots = new Set();
let resizeTimer = null;
window.addEventListener("resize", () => {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => {
    for (const p of plots) {
      if (!p.root.isConnected) {
        plots.delete(p);
        continue;
      }
      p.setSize({ width: widthOf(p.root.parentElement), height: p.height });
    }
  }, 150);
});

/**
 * A time-series plot.
 * @param {HTMLElement} container  emptied and filled
 * @param {object} spec  {title, unit, xLabel, x: number[], series: [{label, values, color?, dash?, width?}],
 *                        height?, sync? (cursor sync key)}
 */
export function linePlot(container, spec) {
  container.replaceChildren();
  container.classList.add("plot");
  const title = document.createElement("div");
  title.className = "plot-title";
  title.textContent = `${spec.title}${spec.unit ? ` (${spec.unit})` : ""}`;
  container.append(title);
  const host = document.createElement("div");
  container.append(host);
  const series = [{ label: spec.xLabel || "t (s)", value: (u, v) => fmtNumber(v) }];
  spec.series.forEach((s, i) => {
    series.push({
      label: s.label,
      stroke: s.color || COLORS[i % COLORS.length],
      width: s.width || 1.5,
      dash: s.dash,
      spanGaps: false,
      value: (u, v) => fmtNumber(v),
      points: { show: false },
    });
  });
  const opts = {
    width: widthOf(container),
    height: spec.height || 220,
    series,
    cursor: spec.sync ? { sync: { key: spec.sync } } : {},
    scales: {
      x: { time: false },
      // Numerical noise around zero or a constant is drawn flat, not magnified to fill the plot.
      y: { range: (u, min, max) => seriesRange(min, max) },
    },
    axes: [
      { label: spec.xLabel || "t (s)", labelSize: 18, size: 36, values: (u, ticks) => tickLabels(ticks) },
      { label: spec.unit || "", labelSize: 18, size: axisSize, values: (u, ticks) => tickLabels(ticks) },
    ],
    legend: { live: true },
  };
  const data = [Float64Array.from(spec.x), ...spec.series.map((s) => s.values.map((v) => (v == null ? null : v)))];
  const u = new uPlot(opts, data, host);
  u.height = opts.height;
  describeCanvases(container, `Plot: ${title.textContent} against ${spec.xLabel || "t (s)"}; series ${spec.series.map((s) => s.label).join(", ")}`);
  container.uplot = u; // the plot's scales and cursor, for tests and overlays
  plots.add(u);
  return u;
}

/** Histogram of `values` (bins by Freedman–Diaconis, 5..40) as uPlot bars with counts on hover. */
export function histogram(container, { title, unit, values, color }) {
  const finite = values.filter((v) => v != null && Number.isFinite(v));
  container.replaceChildren();
  container.classList.add("plot");
  const head = document.createElement("div");
  head.className = "plot-title";
  head.textContent = `${title}${unit ? ` (${unit})` : ""} — ${finite.length} runs`;
  container.append(head);
  if (!finite.length) {
    const p = document.createElement("p");
    p.className = "muted";
    p.textContent = "no finite values";
    container.append(p);
    return null;
  }
  const sorted = [...finite].sort((a, b) => a - b);
  const lo = sorted[0];
  const hi = sorted[sorted.length - 1];
  if (hi === lo) { // every run gave the same value: say it, a bar of made-up width would mislead
    const p = document.createElement("p");
    p.className = "single-value";
    p.textContent = `every run: ${fmtNumber(lo)}${unit ? ` ${unit}` : ""}`;
    container.append(p);
    return null;
  }
  const q = (f) => sorted[Math.min(sorted.length - 1, Math.floor(f * (sorted.length - 1)))];
  const iqr = q(0.75) - q(0.25);
  let bins = iqr > 0 ? Math.ceil((hi - lo) / (2 * iqr * Math.cbrt(1 / sorted.length))) : 10;
  bins = Math.max(5, Math.min(40, bins || 10));
  const width = hi > lo ? (hi - lo) / bins : 1;
  const centres = [];
  const counts = new Array(bins).fill(0);
  for (let i = 0; i < bins; i++) centres.push(lo + (i + 0.5) * width);
  for (const v of sorted) counts[Math.min(bins - 1, Math.floor((v - lo) / width))] += 1;
  const host = document.createElement("div");
  container.append(host);
  const opts = {
    width: widthOf(container),
    height: 170,
    scales: { x: { time: false, range: () => [lo - width / 2, hi + width / 2 + (hi > lo ? 0 : 1)] }, y: { range: (u, a, b) => [0, Math.max(1, b * 1.1)] } },
    series: [
      { label: unit || "value", value: (u, v) => (v == null ? "–" : `${fmtNumber(v - width / 2)} … ${fmtNumber(v + width / 2)}`) },
      {
        label: "runs", stroke: color || COLORS[0], fill: `${color || COLORS[0]}66`, width: 1,
        paths: uPlot.paths.bars({ size: [0.95, Infinity], align: 0 }), points: { show: false },
      },
    ],
    axes: [{ size: 34, values: (u, t) => tickLabels(t), label: unit || "", labelSize: 16 }, { size: axisSize, label: "runs", labelSize: 16 }],
  };
  const u = new uPlot(opts, [centres, counts], host);
  u.height = opts.height;
  describeCanvases(container, `Histogram: ${head.textContent}; from ${fmtNumber(lo)} to ${fmtNumber(hi)}, median ${fmtNumber(q(0.5))}`);
  plots.add(u);
  return u;
}

/**
 * Horizontal box plots on one canvas, one row per entry: whiskers 5–95 %, box 25–75 %, median line,
 * mean dot. entries: [{label, p5, p25, p50, p75, p95, mean}] (each row its own scale, numbers shown).
 */
export function boxPlots(container, { title, entries }) {
  container.replaceChildren();
  container.classList.add("plot");
  const head = document.createElement("div");
  head.className = "plot-title";
  head.textContent = title;
  const canvas = document.createElement("canvas");
  container.append(head, canvas);
  describeCanvases(container, `Box plots: ${title}; ${entries.map((e) => `${e.label} median ${fmtNumber(e.p50)}, 5–95 % ${fmtNumber(e.p5)} … ${fmtNumber(e.p95)}`).join("; ")}`);
  const rowH = 50;
  const w = widthOf(container);
  const h = rowH * entries.length + 10;
  const { ctx, dpr } = sizeCanvas(canvas, w, h);
  ctx.scale(dpr, dpr);
  ctx.font = "12px system-ui, sans-serif";
  const left = Math.min(240, w * 0.38);
  const right = 12;
  entries.forEach((e, i) => {
    const y = 8 + i * rowH + rowH / 2;
    ctx.fillStyle = "#222";
    ctx.textBaseline = "middle";
    ctx.fillText(e.label, 4, y - 6);
    ctx.fillStyle = "#666";
    ctx.fillText(`median ${fmtNumber(e.p50)} · 5–95 % ${fmtNumber(e.p5)} … ${fmtNumber(e.p95)}`, 4, y + 8);
    const lo = Math.min(e.p5, e.mean ?? e.p5);
    const hi = Math.max(e.p95, e.mean ?? e.p95);
    const span = hi > lo ? hi - lo : Math.abs(hi) || 1;
    const x = (v) => left + ((v - lo) / span) * (w - left - right) * 0.96 + (w - left - right) * 0.02;
    if (![e.p5, e.p25, e.p50, e.p75, e.p95].every(Number.isFinite)) return;
    // This row's own numeric axis under its box.
    const axisY = y + 14;
    const rowTicks = hi > lo ? ticks(lo, hi, 4) : [lo];
    const rowLabels = tickLabels(rowTicks);
    ctx.strokeStyle = "#bbb";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(x(lo), axisY);
    ctx.lineTo(x(hi), axisY);
    ctx.stroke();
    ctx.fillStyle = "#555";
    ctx.font = "12px system-ui, sans-serif";
    ctx.textAlign = "center";
    rowTicks.forEach((tv, k) => {
      ctx.beginPath();
      ctx.moveTo(x(tv), axisY);
      ctx.lineTo(x(tv), axisY + 3);
      ctx.stroke();
      ctx.fillText(rowLabels[k], x(tv), axisY + 11);
    });
    ctx.textAlign = "left";
    ctx.font = "12px system-ui, sans-serif";
    ctx.strokeStyle = "#333";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(x(e.p5), y);
    ctx.lineTo(x(e.p25), y);
    ctx.moveTo(x(e.p75), y);
    ctx.lineTo(x(e.p95), y);
    ctx.moveTo(x(e.p5), y - 6);
    ctx.lineTo(x(e.p5), y + 6);
    ctx.moveTo(x(e.p95), y - 6);
    ctx.lineTo(x(e.p95), y + 6);
    ctx.stroke();
    ctx.fillStyle = "#9ec5e8";
    ctx.fillRect(x(e.p25), y - 10, Math.max(1, x(e.p75) - x(e.p25)), 20);
    ctx.strokeRect(x(e.p25), y - 10, Math.max(1, x(e.p75) - x(e.p25)), 20);
    ctx.strokeStyle = "#c00";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x(e.p50), y - 10);
    ctx.lineTo(x(e.p50), y + 10);
    ctx.stroke();
    if (Number.isFinite(e.mean)) {
      ctx.fillStyle = "#000";
      ctx.beginPath();
      ctx.arc(x(e.mean), y, 3, 0, 2 * Math.PI);
      ctx.fill();
    }
  });
  return canvas;
}

/**
 * x–y plot of tracks on a canvas with equal axis scales.
 * spec: {title, xLabel, yLabel, unit, tracks: [{label, x[], y[], color, dash?, width?, marker?}],
 *        rects?: [{x0, y0, x1, y1, label, color}], height?}
 * Wheel zooms about the pointer, drag pans, double-click resets, hover shows the nearest point.
 */
export function xyPlot(container, spec) {
  container.replaceChildren();
  container.classList.add("plot", "xy-plot");
  const head = document.createElement("div");
  head.className = "plot-title";
  head.textContent = spec.title;
  const canvas = document.createElement("canvas");
  const readout = document.createElement("div");
  readout.className = "xy-readout muted";
  readout.textContent = "wheel: zoom · drag: pan · double-click: reset";
  const legend = document.createElement("div");
  legend.className = "xy-legend";
  for (const t of spec.tracks) {
    const item = document.createElement("span");
    item.innerHTML = `<i style="border-color:${t.color}; border-style:${t.dash ? "dashed" : "solid"}"></i>`;
    item.append(document.createTextNode(t.label));
    legend.append(item);
  }
  for (const r of spec.rects || []) {
    const item = document.createElement("span");
    item.innerHTML = `<i style="border-color:${r.color || "#888"}; border-style:dotted"></i>`;
    item.append(document.createTextNode(r.label));
    legend.append(item);
  }
  container.append(head, canvas, legend, readout);
  describeCanvases(container, `x–y plot: ${spec.title}; ${spec.xLabel || "x"} across, ${spec.yLabel || "y"} up${spec.unit ? ` (${spec.unit})` : ""}; ${spec.tracks.map((t) => t.label).join(", ")}`);

  const w = widthOf(container);
  const h = spec.height || Math.round(Math.min(320, w * 0.75));
  const { ctx, dpr } = sizeCanvas(canvas, w, h);
  const pad = { l: 52, r: 10, t: 8, b: 34 };

  let xs = [];
  let ys = [];
  for (const t of spec.tracks) {
    xs = xs.concat(t.x.filter(Number.isFinite));
    ys = ys.concat(t.y.filter(Number.isFinite));
  }
  for (const r of spec.rects || []) {
    xs.push(r.x0, r.x1);
    ys.push(r.y0, r.y1);
  }
  if (!xs.length) {
    xs = [0, 1];
    ys = [0, 1];
  }
  const fitter = spec.equal === false ? fitFree : fitEqual;
  const fit = () => fitter(Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys), w - pad.l - pad.r, h - pad.t - pad.b);
  let home = fit();
  // Room on the left for the widest y tick label (and the rotated axis label), then refit.
  ctx.font = "11px system-ui, sans-serif";
  const widest = Math.max(...tickLabels(ticks(home.y0, home.y1, 5)).map((l) => ctx.measureText(l).width / 1));
  pad.l = Math.max(52, Math.ceil(widest + 28));
  home = fit();
  let view = { ...home };
  // The fitted range and the tracks drawn (label, points), for tests.
  container.xy = { home: () => ({ ...home }), tracks: spec.tracks.map((t) => ({ label: t.label, points: t.x.length })) };

  const toPx = (x, y) => [pad.l + ((x - view.x0) / (view.x1 - view.x0)) * (w - pad.l - pad.r),
    pad.t + (1 - (y - view.y0) / (view.y1 - view.y0)) * (h - pad.t - pad.b)];
  const fromPx = (px, py) => [view.x0 + ((px - pad.l) / (w - pad.l - pad.r)) * (view.x1 - view.x0),
    view.y0 + (1 - (py - pad.t) / (h - pad.t - pad.b)) * (view.y1 - view.y0)];

  function draw(hover) {
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    ctx.font = "11px system-ui, sans-serif";
    // grid and ticks
    ctx.strokeStyle = "#e5e5e5";
    ctx.fillStyle = "#555";
    ctx.lineWidth = 1;
    const xTicks = ticks(view.x0, view.x1, 6);
    const xLabels = tickLabels(xTicks);
    for (const [k, tx] of xTicks.entries()) {
      const [px] = toPx(tx, 0);
      ctx.beginPath();
      ctx.moveTo(px, pad.t);
      ctx.lineTo(px, h - pad.b);
      ctx.stroke();
      ctx.textAlign = "center";
      ctx.fillText(xLabels[k], px, h - pad.b + 13);
    }
    const yTicks = ticks(view.y0, view.y1, 5);
    const yLabels = tickLabels(yTicks);
    for (const [k, ty] of yTicks.entries()) {
      const [, py] = toPx(0, ty);
      ctx.beginPath();
      ctx.moveTo(pad.l, py);
      ctx.lineTo(w - pad.r, py);
      ctx.stroke();
      ctx.textAlign = "right";
      ctx.fillText(yLabels[k], pad.l - 4, py + 4);
    }
    ctx.textAlign = "center";
    ctx.fillText(`${spec.xLabel}${spec.unit ? ` (${spec.unit})` : ""}`, pad.l + (w - pad.l - pad.r) / 2, h - 6);
    ctx.save();
    ctx.translate(12, pad.t + (h - pad.t - pad.b) / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.fillText(`${spec.yLabel}${spec.unit ? ` (${spec.unit})` : ""}`, 0, 0);
    ctx.restore();
    ctx.save();
    ctx.beginPath();
    ctx.rect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
    ctx.clip();
    for (const r of spec.rects || []) {
      const [ax, ay] = toPx(r.x0, r.y1);
      const [bx, by] = toPx(r.x1, r.y0);
      ctx.setLineDash([3, 3]);
      ctx.strokeStyle = r.color || "#888";
      ctx.strokeRect(ax, ay, bx - ax, by - ay);
      ctx.setLineDash([]);
    }
    for (const t of spec.tracks) {
      if (t.points) {
        ctx.fillStyle = t.color;
        for (let i = 0; i < t.x.length; i++) {
          if (!Number.isFinite(t.x[i]) || !Number.isFinite(t.y[i])) continue;
          const [px, py] = toPx(t.x[i], t.y[i]);
          ctx.beginPath();
          ctx.arc(px, py, 2.5, 0, 2 * Math.PI);
          ctx.fill();
        }
        continue;
      }
      ctx.strokeStyle = t.color;
      ctx.lineWidth = t.width || 1.6;
      ctx.setLineDash(t.dash ? [6, 4] : []);
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < t.x.length; i++) {
        if (!Number.isFinite(t.x[i]) || !Number.isFinite(t.y[i])) {
          pen = false;
          continue;
        }
        const [px, py] = toPx(t.x[i], t.y[i]);
        if (pen) ctx.lineTo(px, py);
        else ctx.moveTo(px, py);
        pen = true;
      }
      ctx.stroke();
      ctx.setLineDash([]);
      if (t.marker && t.x.length) {
        const [px, py] = toPx(t.x[0], t.y[0]);
        ctx.beginPath();
        if (t.marker === "ring") { // drawn around what it marks, so a point under it stays visible
          ctx.strokeStyle = t.color;
          ctx.lineWidth = 2;
          ctx.arc(px, py, 6, 0, 2 * Math.PI);
          ctx.stroke();
        } else {
          ctx.fillStyle = t.color;
          ctx.arc(px, py, 3.5, 0, 2 * Math.PI);
          ctx.fill();
        }
      }
    }
    if (hover) {
      const [px, py] = toPx(hover.x, hover.y);
      ctx.strokeStyle = "#000";
      ctx.beginPath();
      ctx.arc(px, py, 5, 0, 2 * Math.PI);
      ctx.stroke();
    }
    ctx.restore();
    ctx.strokeStyle = "#999";
    ctx.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
  }

  function nearest(px, py) {
    let best = null;
    for (const t of spec.tracks) {
      for (let i = 0; i < t.x.length; i += Math.max(1, Math.floor(t.x.length / 2000))) {
        if (!Number.isFinite(t.x[i])) continue;
        const [qx, qy] = toPx(t.x[i], t.y[i]);
        const d = (qx - px) ** 2 + (qy - py) ** 2;
        if (!best || d < best.d) best = { d, x: t.x[i], y: t.y[i], label: t.label, i, t: t.t ? t.t[i] : null };
      }
    }
    return best && best.d < 400 ? best : null;
  }

  let drag = null;
  canvas.addEventListener("mousedown", (e) => {
    drag = { x: e.offsetX, y: e.offsetY, view: { ...view } };
  });
  window.addEventListener("mouseup", () => {
    drag = null;
  });
  canvas.addEventListener("mousemove", (e) => {
    if (drag) {
      const dx = ((e.offsetX - drag.x) / (w - pad.l - pad.r)) * (drag.view.x1 - drag.view.x0);
      const dy = ((e.offsetY - drag.y) / (h - pad.t - pad.b)) * (drag.view.y1 - drag.view.y0);
      view = { x0: drag.view.x0 - dx, x1: drag.view.x1 - dx, y0: drag.view.y0 + dy, y1: drag.view.y1 + dy };
      draw();
      return;
    }
    const hit = nearest(e.offsetX, e.offsetY);
    if (hit) {
      readout.textContent = `${hit.label}: ${spec.xLabel} = ${fmtNumber(hit.x)}, ${spec.yLabel} = ${fmtNumber(hit.y)}${spec.unit ? ` ${spec.unit}` : ""}${hit.t != null ? ` at t = ${fmtNumber(hit.t)} s` : ""}`;
    }
    draw(hit);
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const [cx, cy] = fromPx(e.offsetX, e.offsetY);
    const k = e.deltaY > 0 ? 1.2 : 1 / 1.2;
    view = { x0: cx + (view.x0 - cx) * k, x1: cx + (view.x1 - cx) * k, y0: cy + (view.y0 - cy) * k, y1: cy + (view.y1 - cy) * k };
    draw();
  }, { passive: false });
  canvas.addEventListener("dblclick", () => {
    view = { ...home };
    draw();
  });
  draw();
  return { canvas, draw };
}

/** Independent x and y ranges (a scatter of two different quantities), padded by 6 %. */
function fitFree(x0, x1, y0, y1) {
  const padOf = (a, b) => (b > a ? (b - a) * 0.06 : Math.abs(a) * 0.05 || 1);
  return { x0: x0 - padOf(x0, x1), x1: x1 + padOf(x0, x1), y0: y0 - padOf(y0, y1), y1: y1 + padOf(y0, y1) };
}

function fitEqual(x0, x1, y0, y1, pw, ph) {
  let dx = x1 - x0 || 1;
  let dy = y1 - y0 || 1;
  const cx = (x0 + x1) / 2;
  const cy = (y0 + y1) / 2;
  dx *= 1.08;
  dy *= 1.08;
  const scale = Math.max(dx / pw, dy / ph);
  return { x0: cx - (scale * pw) / 2, x1: cx + (scale * pw) / 2, y0: cy - (scale * ph) / 2, y1: cy + (scale * ph) / 2 };
}

function ticks(a, b, n) {
  const span = b - a;
  if (!(span > 0)) return [a];
  const raw = span / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(a / step) * step; v <= b + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

export { fmtNumber };


/** A new plot container ``<div class="plot-box" id=…>`` appended to ``container``. */
export function plotBox(container, id) {
  const d = document.createElement("div");
  d.className = "plot-box";
  d.id = id;
  container.append(d);
  return d;
}
