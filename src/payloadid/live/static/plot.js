// payloadid's small canvas plotter: lines, a band, horizontal and vertical markers.
// Shipped with the package so the dashboard needs no network.
"use strict";
const Plot = (() => {
  function niceTicks(lo, hi, n) {
    const span = hi - lo || 1, raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map(m => m * mag).find(s => s >= raw) || raw;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12; v += step) out.push(+v.toPrecision(12));
    return out;
  }
  function draw(canvas, spec) {
    // spec: {x: [...], series: [{y, color, band?: [lo[], hi[]]}], hlines: [{y, color, label}],
    //        vlines: [{x, color, label}], xlabel, ylabel, xmin?, xmax?, ymin?, ymax?}
    const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== w * dpr) { canvas.width = w * dpr; canvas.height = h * dpr; }
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    const L = 56, R = 12, T = 10, B = 30, pw = w - L - R, ph = h - T - B;
    const xs = spec.x || [];
    let xmin = spec.xmin, xmax = spec.xmax, ymin = spec.ymin, ymax = spec.ymax;
    if (xmin === undefined) xmin = xs.length ? Math.min(...xs) : 0;
    if (xmax === undefined) xmax = xs.length ? Math.max(...xs) : 1;
    if (xmax <= xmin) xmax = xmin + 1;
    if (ymin === undefined || ymax === undefined) {
      let lo = Infinity, hi = -Infinity;
      for (const s of spec.series) {
        const ys = s.band ? s.band[0].concat(s.band[1]) : s.y;
        for (const v of ys) if (isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      }
      for (const l of spec.hlines || []) if (isFinite(l.y)) { lo = Math.min(lo, l.y); hi = Math.max(hi, l.y); }
      if (!isFinite(lo)) { lo = 0; hi = 1; }
      const pad = 0.08 * ((hi - lo) || Math.abs(hi) || 1);
      ymin = ymin === undefined ? lo - pad : ymin; ymax = ymax === undefined ? hi + pad : ymax;
    }
    const X = v => L + (v - xmin) / (xmax - xmin) * pw, Y = v => T + (1 - (v - ymin) / (ymax - ymin)) * ph;
    g.font = "11px sans-serif"; g.strokeStyle = "#ddd"; g.fillStyle = "#555"; g.lineWidth = 1;
    for (const t of niceTicks(ymin, ymax, 5)) {
      g.beginPath(); g.moveTo(L, Y(t)); g.lineTo(L + pw, Y(t)); g.stroke();
      g.fillText(String(t), 4, Y(t) + 4);
    }
    for (const t of niceTicks(xmin, xmax, 6)) {
      g.beginPath(); g.moveTo(X(t), T); g.lineTo(X(t), T + ph); g.stroke();
      g.fillText(String(t), X(t) - 10, T + ph + 14);
    }
    if (spec.xlabel) g.fillText(spec.xlabel, L + pw / 2 - 20, h - 4);
    if (spec.ylabel) { g.save(); g.translate(12, T + ph / 2 + 20); g.rotate(-Math.PI / 2); g.restore(); }
    g.save(); g.beginPath(); g.rect(L, T, pw, ph); g.clip();
    for (const s of spec.series) {
      if (s.band && xs.length) {
        g.fillStyle = s.bandColor || "rgba(40,100,200,0.18)"; g.beginPath();
        xs.forEach((x, i) => i ? g.lineTo(X(x), Y(s.band[1][i])) : g.moveTo(X(x), Y(s.band[1][i])));
        for (let i = xs.length - 1; i >= 0; i--) g.lineTo(X(xs[i]), Y(s.band[0][i]));
        g.closePath(); g.fill();
      }
      g.strokeStyle = s.color || "#2864c8"; g.lineWidth = s.width || 1.5; g.beginPath();
      let on = false;
      xs.forEach((x, i) => {
        const v = s.y[i];
        if (!isFinite(v)) { on = false; return; }
        on ? g.lineTo(X(x), Y(v)) : g.moveTo(X(x), Y(v)); on = true;
      });
      g.stroke();
    }
    for (const l of spec.hlines || []) {
      if (!isFinite(l.y)) continue;
      g.strokeStyle = l.color || "#c00"; g.setLineDash([6, 4]); g.beginPath();
      g.moveTo(L, Y(l.y)); g.lineTo(L + pw, Y(l.y)); g.stroke(); g.setLineDash([]);
      if (l.label) { g.fillStyle = l.color || "#c00"; g.fillText(l.label, L + 4, Y(l.y) - 4); }
    }
    for (const l of spec.vlines || []) {
      g.strokeStyle = l.color || "#888"; g.beginPath(); g.moveTo(X(l.x), T); g.lineTo(X(l.x), T + ph); g.stroke();
      if (l.label) { g.fillStyle = l.color || "#888"; g.fillText(l.label, X(l.x) + 3, T + 12); }
    }
    g.restore();
    g.strokeStyle = "#999"; g.strokeRect(L, T, pw, ph);
  }
  return { draw };
})();
