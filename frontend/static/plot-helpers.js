/* Helpers of the error plots (compare and run pages), added to window.RC: histogram bins
   computed in the page from per-point errors (linear bins of a "nice" width, or log-spaced
   bins on a 1–1.5–2–3–5–7 sequence), the counts in them, the empirical CDF, and readable
   ticks for a log axis (0.01, 0.1, 1, 10 mm — or 1/2/5 steps when the range is short).
   Loaded after api.js, before the page's own script. */
(function () {
  "use strict";
  const RC = window.RC;
  const LOG_STEPS = [1, 1.5, 2, 3, 5, 7];   // log-spaced bin edges per decade: roughly even in log10

  /** A bin width of 1, 2, 2.5 or 5 × 10^k close to `span / n` (mm). */
  function niceStep(span, n) {
    const raw = span > 0 ? span / Math.max(1, n) : 1;
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const m = raw / p;
    return p * (m <= 1 ? 1 : m <= 2 ? 2 : m <= 2.5 ? 2.5 : m <= 5 ? 5 : 10);
  }

  function quantile(sorted, q) {
    if (!sorted.length) return NaN;
    const pos = (sorted.length - 1) * q;
    const i = Math.floor(pos);
    return i + 1 < sorted.length ? sorted[i] + (pos - i) * (sorted[i + 1] - sorted[i]) : sorted[i];
  }

  /** Edges of equal bins covering `values` (all series pooled): from 0 (`from0`, for norms) or
      symmetric about 0 (`symmetric`, for signed components) or from the minimum; the width
      from the Freedman–Diaconis rule rounded to a nice step, the count kept in [minBins, maxBins]. */
  function linearBins(values, opts) {
    const o = Object.assign({ from0: false, symmetric: false, minBins: 8, maxBins: 30 }, opts || {});
    const v = values.filter(RC.finite).sort((a, b) => a - b);
    if (!v.length) return [0, 1];
    let lo = v[0];
    let hi = v[v.length - 1];
    if (o.symmetric) { hi = Math.max(Math.abs(lo), Math.abs(hi)); lo = -hi; }
    if (o.from0) lo = Math.min(0, lo);
    if (!(hi > lo)) hi = lo + (Math.abs(lo) || 1);
    const iqr = quantile(v, 0.75) - quantile(v, 0.25);
    const fd = iqr > 0 ? 2 * iqr * Math.pow(v.length, -1 / 3) : (hi - lo) / o.minBins;
    const n = Math.min(o.maxBins, Math.max(o.minBins, Math.ceil((hi - lo) / fd)));
    let step = niceStep(hi - lo, n);
    while ((hi - lo) / step > o.maxBins + (o.symmetric ? 2 : 1)) step = niceStep(hi - lo, (hi - lo) / step / 2);
    const i0 = Math.floor(lo / step);
    const i1 = Math.max(i0 + 1, Math.ceil(hi / step));
    const edges = [];
    for (let i = i0; i <= i1; i += 1) edges.push(Number((i * step).toPrecision(12)));
    if (edges[0] > v[0]) edges.unshift(Number(((i0 - 1) * step).toPrecision(12)));
    if (edges[edges.length - 1] < v[v.length - 1]) edges.push(Number(((i1 + 1) * step).toPrecision(12)));
    return edges;
  }

  /** Log-spaced edges (…, 0.1, 0.15, 0.2, 0.3, 0.5, 0.7, 1, …) covering the positive `values`. */
  function logBins(values) {
    const v = values.filter((x) => RC.finite(x) && x > 0);
    if (!v.length) return [0.1, 1];
    const lo = Math.min(...v);
    const hi = Math.max(...v);
    const all = [];
    for (let k = Math.floor(Math.log10(lo)) - 1; k <= Math.ceil(Math.log10(hi)) + 1; k += 1) {
      for (const m of LOG_STEPS) all.push(Number((m * Math.pow(10, k)).toPrecision(6)));
    }
    const first = all.filter((e) => e <= lo).pop();
    const last = all.find((e) => e >= hi && e > first);
    const edges = all.filter((e) => e >= first && e <= last);
    return edges;
  }

  /** Counts of `values` in [edges[i], edges[i+1]) — the last bin closed, as numpy.histogram. */
  function countIn(values, edges) {
    const counts = new Array(edges.length - 1).fill(0);
    const last = edges.length - 2;
    for (const x of values) {
      if (!RC.finite(x) || x < edges[0] || x > edges[last + 1]) continue;
      let i = 0;
      while (i < last && x >= edges[i + 1]) i += 1;
      counts[i] += 1;
    }
    return counts;
  }

  /** The empirical CDF as a step line: x = sorted values, y = fraction of poses with |e| ≤ x
      (a first point at (min, 0), so the step up to 1/n is drawn); y ends at exactly 1. */
  function ecdf(values) {
    const v = values.filter(RC.finite).sort((a, b) => a - b);
    const n = v.length;
    if (!n) return { x: [], y: [] };
    return { x: [v[0], ...v], y: [0, ...v.map((_, i) => (i + 1) / n)] };
  }

  function tickText(v) { return Number(v.toPrecision(2)).toString(); }

  /** Ticks for a log axis over [lo, hi] (positive): powers of ten when they give ≥ 3 labels,
      else 1, 2, 5 × 10^k, else 1, 1.5, 2, 3, 5, 7 × 10^k. {tickvals, ticktext, range (log10)}. */
  function logTicks(lo, hi) {
    if (!(lo > 0)) lo = hi > 0 ? hi / 100 : 0.01;
    if (!(hi > lo)) hi = lo * 10;
    const range = [Math.log10(lo) - 0.08, Math.log10(hi) + 0.08];
    const within = (m) => {
      const out = [];
      for (let k = Math.floor(Math.log10(lo)) - 1; k <= Math.ceil(Math.log10(hi)) + 1; k += 1) {
        for (const f of m) {
          const t = Number((f * Math.pow(10, k)).toPrecision(6));
          const l = Math.log10(t);
          if (l >= range[0] && l <= range[1]) out.push(t);
        }
      }
      return out;
    };
    let vals = within([1]);
    if (vals.length < 3) vals = within([1, 2, 5]);
    if (vals.length < 3) vals = within(LOG_STEPS);
    return { tickvals: vals, ticktext: vals.map(tickText), range };
  }

  /** A log axis (RC.axis) over the positive values given, with `logTicks`' labels. */
  function logAxis(title, values, extra) {
    const v = values.filter((x) => RC.finite(x) && x > 0);
    const t = logTicks(Math.min(...v), Math.max(...v));
    return RC.axis(title, Object.assign({ type: "log", tickmode: "array", tickvals: t.tickvals, ticktext: t.ticktext, range: t.range }, extra || {}));
  }

  /** "rgba(r,g,b,a)" of a "#rrggbb" colour. */
  function alpha(hex, a) {
    const n = parseInt(hex.slice(1), 16);
    return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${a})`;
  }

  /** Bar centres, [lo, hi] pairs and widths of `edges`. */
  function binsOf(edges) {
    const lo = edges.slice(0, -1);
    return { centers: lo.map((e, i) => (e + edges[i + 1]) / 2), ranges: lo.map((e, i) => [e, edges[i + 1]]), widths: lo.map((e, i) => edges[i + 1] - e) };
  }

  Object.assign(RC, { niceStep, linearBins, logBins, countIn, ecdf, logTicks, logAxis, alpha, binsOf, quantile });
})();
