/* Comparison page (/compare?ids=1,2,3): schemes on the same validation poses, from
   GET /api/runs/compare. Every trace is named by its series' label ("before (nominal)",
   "#12 T-10"), shown in the plot's legend, and carries meta = [series key, label] (key
   "before" or the run id as a string, as the API's histograms and errors_mm name them).
   * hist-norm / hist-x / hist-y / hist-z: exactly the API's shared edges and counts (one bar
     trace per series, x = bin centres, width = bin widths, customdata = [lo, hi] mm);
   * hist-calibrated: the calibrated series only, bins of their own computed here from the
     per-point |e| (errors_mm), grouped bars, customdata = [lo, hi] mm;
   * plot-ecdf: the empirical CDF of |e| per series (fraction of poses with |e| ≤ x);
   * plot-mae, plot-per-point (log axis with 0.01 / 0.1 / 1 mm ticks). */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, num } = RC;
  const AXES = ["x", "y", "z"];

  function requestedIds() {
    const raw = new URLSearchParams(window.location.search).get("ids") || "";
    return raw.split(",").map((t) => t.trim()).filter(Boolean);
  }

  /** Display series: "before" then the runs in the API's scheme order (GET /api/schemes),
      each labelled as GET /api/runs names it (`scheme_label`: its robot's controller labels). */
  function seriesOf(data, listed) {
    const known = new Map(listed.map((r) => [r.id, r]));
    const runs = data.runs.map((r) => Object.assign({}, known.get(r.id) || {}, r)).sort((a, b) => RC.schemeOrder(a.scheme) - RC.schemeOrder(b.scheme) || a.id - b.id);
    const used = new Map();
    const series = [{ key: "before", label: RC.schemeLabel("before"), color: RC.COLORS.before, stats: data.before, run: null }];
    runs.forEach((r, i) => {
      const n = used.get(r.scheme) || 0;
      used.set(r.scheme, n + 1);
      const color = n === 0 && RC.COLORS[r.scheme] ? RC.COLORS[r.scheme] : RC.EXTRA[i % RC.EXTRA.length];
      series.push({ key: String(r.id), label: RC.runLabel(r), color, stats: r.stats, run: r });
    });
    return series;
  }

  function legend(series) {
    fill("compare-legend", series.map((s) => h("span", { class: "legend-item", dataset: { series: s.key } },
      h("span", { class: "sw", style: `background:${s.color}` }), s.run ? link(`/runs/${s.run.id}`, s.label) : s.label)));
  }

  function improvement(before, after) {
    return RC.finite(before) && before > 0 && RC.finite(after) ? 100 * (1 - after / before) : null;
  }

  function renderSummary(series) {
    const b = series[0].stats;
    const cols = [
      { label: "series", render: (s) => (s.run ? link(`/runs/${s.run.id}`, s.label) : s.label) },
      { label: "mean", num: true, render: (s) => num(s.stats.mean, 4) },
      { label: "RMS", num: true, render: (s) => num(s.stats.rms, 4) },
      { label: "std", num: true, render: (s) => num(s.stats.std, 4) },
      { label: "max", num: true, render: (s) => num(s.stats.max, 4) },
      { label: "p95", num: true, render: (s) => num(s.stats.p95, 4) },
      { label: "MAE x", num: true, render: (s) => num(s.stats.mae_x, 4) },
      { label: "MAE y", num: true, render: (s) => num(s.stats.mae_y, 4) },
      { label: "MAE z", num: true, render: (s) => num(s.stats.mae_z, 4) },
      { label: "mean vs before", num: true, title: "improvement: 1 − mean / mean before", render: (s) => (s.run ? RC.pct(improvement(b.mean, s.stats.mean)) : "—") },
      { label: "RMS vs before", num: true, title: "improvement: 1 − RMS / RMS before", render: (s) => (s.run ? RC.pct(improvement(b.rms, s.stats.rms)) : "—") },
      { label: "max vs before", num: true, title: "improvement: 1 − max / max before", render: (s) => (s.run ? RC.pct(improvement(b.max, s.stats.max)) : "—") },
    ];
    fill("summary-box", RC.table(cols, series, { id: "summary-table", rowClass: (s) => (s.run ? null : "before") }),
      h("p", { class: "hint" }, "Statistics of the 3D error norm (mean, RMS, std, max, p95) and per-axis mean absolute error, all in mm. Improvements in % of the nominal model's value (before)."));
    const keys = ["mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z"];
    fill("summary-csv", RC.csvButton("summary-csv-button", "comparison-summary.csv", () => ({
      header: ["series", "run_id", "scheme", ...keys.map((k) => `${k}_mm`), "mean_improvement_pct", "rms_improvement_pct", "max_improvement_pct"],
      rows: series.map((s) => [s.key, s.run ? s.run.id : "", s.run ? s.run.scheme : "before", ...keys.map((k) => s.stats[k]),
        s.run ? improvement(b.mean, s.stats.mean) : null, s.run ? improvement(b.rms, s.stats.rms) : null, s.run ? improvement(b.max, s.stats.max) : null]),
    })));
  }

  const LEGEND = { orientation: "h", x: 0, y: 1.02, xanchor: "left", yanchor: "bottom", font: { size: 11.5 } };
  const HOVER_BIN = "%{meta[1]}<br>%{customdata[0]:.4g} … %{customdata[1]:.4g} mm: %{y} pose(s)<extra></extra>";

  function layout(extra) { return Object.assign({ showlegend: true, legend: LEGEND, margin: { l: 62, r: 16, t: 44, b: 50 } }, extra); }

  /** The API's histogram (shared edges): "before" filled light, each scheme as a solid outline. */
  function renderHistogram(key, hist, series, title) {
    const edges = hist.edges;
    const { centers, widths, ranges } = RC.binsOf(edges);
    const present = series.filter((s) => Array.isArray(hist[s.key]));
    const traces = present.map((s) => ({
      type: "bar", name: s.label, meta: [s.key, s.label], x: centers, y: hist[s.key], width: widths, customdata: ranges,
      marker: { color: RC.alpha(s.color, s.run ? 0.12 : 0.45), line: { color: s.color, width: s.run ? 2 : 1 } },
      hovertemplate: HOVER_BIN,
    }));
    RC.plot(`hist-${key}`, traces, layout({
      barmode: "overlay", bargap: 0,
      xaxis: RC.axis(title, { range: [edges[0], edges[edges.length - 1]] }), yaxis: RC.axis("poses per bin", { rangemode: "tozero" }),
    }));
    fill(`hist-${key}-csv`, RC.csvButton(`hist-${key}-csv-button`, `histogram-${key}.csv`, () => ({
      header: ["bin_lo_mm", "bin_hi_mm", ...present.map((s) => s.key)],
      rows: ranges.map((b, i) => [b[0], b[1], ...present.map((s) => hist[s.key][i])]),
    })));
    return widths[0];
  }

  /** The calibrated series only, on bins of their own (from errors_mm), as grouped bars. */
  function renderCalibrated(norms, series, sharedWidth) {
    const runs = series.filter((s) => s.run);
    const edges = RC.linearBins(runs.flatMap((s) => norms.get(s.key)), { from0: true });
    const { centers, ranges } = RC.binsOf(edges);
    const counts = new Map(runs.map((s) => [s.key, RC.countIn(norms.get(s.key), edges)]));
    const width = edges[1] - edges[0];
    RC.plot("hist-calibrated", runs.map((s) => ({
      type: "bar", name: s.label, meta: [s.key, s.label], x: centers, y: counts.get(s.key), customdata: ranges,
      marker: { color: s.color, line: { color: "#ffffff", width: 0.5 } }, hovertemplate: HOVER_BIN,
    })), layout({
      barmode: "group", bargap: 0.12, bargroupgap: 0.04,
      xaxis: RC.axis("|e| (mm)", { range: [edges[0], edges[edges.length - 1]] }), yaxis: RC.axis("poses per bin", { rangemode: "tozero" }),
    }));
    fill("hist-calibrated-aside", `after calibration only: bins of ${RC.sig(width, 3)} mm computed here from the per-point errors`,
      RC.finite(sharedWidth) ? ` (the shared histogram's: ${RC.sig(sharedWidth, 3)} mm)` : "");
    fill("hist-calibrated-csv", RC.csvButton("hist-calibrated-csv-button", "histogram-norm-calibrated.csv", () => ({
      header: ["bin_lo_mm", "bin_hi_mm", ...runs.map((s) => s.key)],
      rows: ranges.map((b, i) => [b[0], b[1], ...runs.map((s) => counts.get(s.key)[i])]),
    })));
  }

  /** Empirical CDF of |e| per series on a log axis, with the median and 95 % lines. */
  function renderEcdf(norms, series) {
    const curves = new Map(series.map((s) => [s.key, RC.ecdf(norms.get(s.key))]));
    const all = series.flatMap((s) => norms.get(s.key));
    const level = (y, text) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y, line: { color: "#9aa3b2", dash: "dot", width: 1 }, label: { text, textposition: "start", font: { size: 10, color: "#5f6878" } } });
    RC.plot("plot-ecdf", series.map((s) => ({
      type: "scatter", mode: "lines", name: s.label, meta: [s.key, s.label], x: curves.get(s.key).x, y: curves.get(s.key).y,
      line: { color: s.color, width: 2, shape: "hv" }, hovertemplate: "%{meta[1]}<br>|e| ≤ %{x:.4g} mm on %{y:.1%} of the poses<extra></extra>",
    })), layout({
      xaxis: RC.logAxis("|e| (mm, log scale)", all), yaxis: RC.axis("fraction of poses with |e| ≤ x", { range: [0, 1.02], tickformat: ".0%", dtick: 0.25 }),
      shapes: [level(0.5, "median"), level(0.95, "95 %")],
    }));
    fill("ecdf-csv", RC.csvButton("ecdf-csv-button", "ecdf-norm.csv", () => ({
      header: ["series", "norm_mm", "fraction_le"],
      rows: series.flatMap((s) => curves.get(s.key).x.slice(1).map((x, i) => [s.key, x, curves.get(s.key).y[i + 1]])),
    })));
  }

  function renderMae(series) {
    const traces = series.map((s) => ({
      type: "bar", name: s.label, meta: [s.key, s.label], x: AXES.map((a) => `e${a}`), y: AXES.map((a) => s.stats[`mae_${a}`]),
      marker: { color: s.color }, hovertemplate: "%{meta[1]}<br>MAE %{x}: %{y:.4f} mm<extra></extra>",
    }));
    RC.plot("plot-mae", traces, layout({ barmode: "group", xaxis: RC.axis("axis"), yaxis: RC.axis("mean absolute error (mm)", { rangemode: "tozero" }) }));
    fill("mae-csv", RC.csvButton("mae-csv-button", "mae-per-axis.csv", () => ({
      header: ["series", "mae_x_mm", "mae_y_mm", "mae_z_mm"], rows: series.map((s) => [s.key, ...AXES.map((a) => s.stats[`mae_${a}`])]),
    })));
  }

  function renderPoints(data, series, norms) {
    const ids = data.pose_ids;
    RC.plot("plot-per-point", series.map((s) => ({
      type: "scatter", mode: "lines+markers", name: s.label, meta: [s.key, s.label], x: ids, y: norms.get(s.key),
      line: { color: s.color, width: 1 }, marker: { size: 4 }, hovertemplate: "%{meta[1]}<br>%{x}: %{y:.4f} mm<extra></extra>",
    })), layout({ xaxis: RC.axis("validation pose", { type: "category" }), yaxis: RC.logAxis("|e| (mm, log scale)", series.flatMap((s) => norms.get(s.key))) }));
    fill("per-point-plot-csv", RC.csvButton("per-point-plot-csv-button", "per-point-norm.csv", () => ({
      header: ["pose_id", ...series.map((s) => `${s.key}_norm_mm`)], rows: ids.map((id, i) => [id, ...series.map((s) => norms.get(s.key)[i])]),
    })));
    const cols = [{ label: "#", num: true, render: (_, i) => i + 1 }, { label: "pose id", render: (id) => h("code", {}, id) }];
    series.forEach((s) => cols.push({ label: `${s.label} |e|`, num: true, render: (_, i) => num(norms.get(s.key)[i], 4) }));
    fill("points-box", RC.table(cols, ids, { id: "points-table" }));
    fill("points-csv", RC.csvButton("points-csv-button", "per-point-errors.csv", () => {
      const header = ["pose_id"];
      series.forEach((s) => header.push(`${s.key}_ex_mm`, `${s.key}_ey_mm`, `${s.key}_ez_mm`, `${s.key}_norm_mm`));
      return { header, rows: ids.map((id, i) => [id, ...series.flatMap((s) => [...data.errors_mm[s.key][i], norms.get(s.key)[i]])]) };
    }));
  }

  function renderGroups(runs) {
    const groups = RC.comparableGroups(runs);
    const done = runs.filter((r) => r.status === "succeeded");
    fill("compare-groups", groups.length
      ? h("ul", { class: "plain", id: "compare-group-list" }, groups.map((g) => h("li", {},
        h("a", { href: RC.compareHref(g.runs.map((r) => r.id)), class: "compare-link" }, `${g.text}: ${g.runs.map(RC.runLabel).join(", ")}`))))
      : h("p", { class: "state empty" }, done.length
        ? "No two succeeded runs share their validation poses yet. Start runs of other schemes with the same validation campaign (or the same split) to compare them."
        : "No succeeded run yet: start runs from a campaign page, then compare them here."));
  }

  async function load() {
    await RC.schemesReady;
    const ids = requestedIds();
    const form = byId("compare-form");
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      const v = byId("compare-ids").value.split(/[\s,;]+/).filter(Boolean).join(",");
      window.location.href = RC.url(`/compare?ids=${encodeURIComponent(v)}`);
    });
    const runsP = api("/api/runs").then((d) => { renderGroups(d.items); return d.items; })
      .catch((e) => { RC.showError("compare-groups", e, "GET /api/runs"); return []; });
    if (!ids.length) {
      fill("compare-error", h("p", { class: "state empty", id: "compare-empty" }, "No runs chosen: pick a group of runs below, or type their ids."));
      return;
    }
    fill("compare-loading", h("p", { class: "state loading" }, `Loading the comparison of runs ${ids.join(", ")}…`));
    let data;
    try {
      data = await api(`/api/runs/compare?ids=${encodeURIComponent(ids.join(","))}`);
    } catch (e) {
      RC.clear("compare-loading");
      RC.showError("compare-error", e, `Runs ${ids.join(", ")} cannot be compared`);
      return;
    }
    RC.clear("compare-loading");
    const runs = await runsP;
    const series = seriesOf(data, runs);
    const first = runs.find((r) => r.id === data.runs[0].id);
    fill("compare-head", h("h1", {}, "Compare schemes ", h("span", { class: "sub" }, series.slice(1).map((s) => s.label).join(" · "))),
      h("div", { class: "meta" }, h("span", {}, h("b", {}, "validation poses"), String(data.pose_ids.length)),
        first ? h("span", {}, h("b", {}, "validated on"), first.validation_campaign_id ? link(`/campaigns/${first.validation_campaign_id}`, `campaign #${first.validation_campaign_id}`) : RC.validationText(first)) : null,
        first ? h("span", {}, h("b", {}, "identified on"), link(`/campaigns/${first.campaign_id}`, `campaign #${first.campaign_id}`)) : null,
        first ? h("span", {}, h("b", {}, "robot"), link(`/robots/${first.robot_id}`, `#${first.robot_id}`)) : null));
    document.title = `Compare ${series.slice(1).map((s) => s.label).join(", ")} · robocal`;
    byId("compare-result").hidden = false;
    fill("summary-aside", `3D position error on ${data.pose_ids.length} validation poses (never used to identify), mm`);
    legend(series);
    renderSummary(series);
    const norms = new Map(series.map((s) => [s.key, (data.errors_mm[s.key] || []).map((e) => Math.hypot(e[0], e[1], e[2]))]));
    const shared = renderHistogram("norm", data.histograms.norm, series, "|e| (mm)");
    renderCalibrated(norms, series, shared);
    renderEcdf(norms, series);
    AXES.forEach((a) => renderHistogram(a, data.histograms[a], series, `e${a} (mm)`));
    renderMae(series);
    renderPoints(data, series, norms);
  }

  load().finally(RC.ready);
})();
