/* Run page: live job progress, then the result: validation summary, per-point residuals
   (flagged outliers marked), the points table and re-solve without them (run-outliers.js),
   identified parameters with σ, identifiability (singular values, O1–O5, redundant and
   unobservable parameters), convergence, compensated targets, "Load into the controller"
   (the controller's files and its parameter table: run-controller.js) and the 3D view. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, num, sig, badge, finite } = RC;
  const runId = Number(byId("page").dataset.runId);
  let run = null;
  let robot = null;

  // --- header and job ---------------------------------------------------------------------
  function renderHead() {
    const o = run.options || {};
    fill("run-head",
      h("h1", {}, `Run #${run.id} `, h("span", { class: "sub", title: RC.runTitle(run) }, `${RC.runScheme(run)} scheme`), " ", h("span", { id: "run-status" }, badge(run.status))),
      h("div", { class: "meta" },
        h("span", {}, h("b", {}, "robot"), link(`/robots/${run.robot_id}`, robot ? `#${robot.id} ${robot.name} v${robot.version}` : `#${run.robot_id}`)),
        h("span", {}, h("b", {}, "identified on"), link(`/campaigns/${run.campaign_id}`, `campaign #${run.campaign_id}`)),
        h("span", {}, h("b", {}, "validated on"), run.validation_campaign_id ? link(`/campaigns/${run.validation_campaign_id}`, `campaign #${run.validation_campaign_id}`) : RC.validationText(run)),
        run.controller ? h("span", { id: "run-controller" }, h("b", {}, "controller"), h("code", { title: robot && robot.controller_title ? robot.controller_title : null }, run.controller)) : null,
        h("span", {}, h("b", {}, "loss"), o.loss || "linear"),
        h("span", {}, h("b", {}, "noise σ"), o.noise_mm ? `${o.noise_mm} mm` : "estimated"),
        o.parameters ? h("span", {}, h("b", {}, "parameters"), `${o.parameters.length} chosen`) : null,
        o.parent_run_id ? h("span", { id: "run-parent" }, h("b", {}, "re-solve of"), link(`/runs/${o.parent_run_id}`, `run #${o.parent_run_id}`, { id: "run-parent-link" })) : null,
        (o.exclude_pose_ids || []).length ? h("span", { id: "run-excluded", title: o.exclude_pose_ids.join(", ") }, h("b", {}, "excluded:"), excludedText(o.exclude_pose_ids)) : null,
        h("span", {}, h("b", {}, "created"), RC.date(run.created_at, true)),
        h("span", {}, h("b", {}, "finished"), RC.date(run.finished_at, true))),
      h("p", { class: "hint" }, RC.runTitle(run)));
  }

  /** "P017, P042 (2 poses)", the first ten ids then "… and N more". */
  function excludedText(ids) {
    const head = ids.slice(0, 10).join(", ");
    return `${head}${ids.length > 10 ? ` … and ${ids.length - 10} more` : ""} (${ids.length} pose${ids.length === 1 ? "" : "s"})`;
  }

  function seconds(a, b) {
    if (!a || !b) return null;
    return (new Date(b) - new Date(a)) / 1000;
  }

  function jobFooter(job) {
    const parts = [`job #${job.id} (${job.kind})`, `attempt ${job.attempts}`];
    const dur = seconds(job.started_at, job.finished_at);
    if (dur !== null) parts.push(`ran ${dur.toFixed(1)} s`);
    if (job.heartbeat_at && !RC.FINISHED.includes(job.status)) parts.push(["heartbeat ", RC.date(job.heartbeat_at, true)]);
    return h("p", { class: "hint", id: "job-footer" }, parts.flatMap((p, i) => (i ? [" · ", p] : [p])));
  }

  async function followJob() {
    if (!run.job_id) {
      RC.empty("job-box", "This run has no job recorded.");
      return;
    }
    const box = RC.jobBox("job");
    const cancel = h("button", { type: "button", id: "job-cancel", onclick: async () => {
      cancel.disabled = true;
      try { await api(`/api/jobs/${run.job_id}/cancel`, { method: "POST" }); } catch (e) { RC.showError(errs, e, "Cancel"); cancel.disabled = false; }
    } }, "Cancel job");
    const errs = h("div", { id: "job-cancel-error" });
    const footer = h("div");
    fill("job-box", box, h("div", { class: "row" }, cancel), errs, footer);
    let job;
    try {
      job = await RC.followJob(run.job_id, (j) => {
        box.update(j);
        cancel.hidden = RC.FINISHED.includes(j.status);
        fill(footer, jobFooter(j));
        fill("run-status", badge(j.status));
        if (!run.result) showNoResult(j);
      }, 500);
    } catch (e) {
      RC.showError("job-box", e, `Job #${run.job_id}`);
      return;
    }
    if (!run.result || !run.finished_at) {
      try {
        run = await api(`/api/runs/${runId}`);   // the result, finished_at and the final status
        renderHead();
        fill("run-status", badge(job.status));
      } catch (e) {
        RC.showError("result-empty", e, "Reading the result");
        return;
      }
    }
    if (run.result) await renderResult();
    else showNoResult(job);
  }

  function showNoResult(job) {
    const s = job.status;
    const text = s === "failed" ? `No result: job #${job.id} failed (its error is shown above).`
      : s === "cancelled" ? `No result: job #${job.id} was cancelled.`
      : s === "succeeded" ? "The job succeeded but the run holds no result."
      : `No result yet: the job is ${s}. Results appear here when it succeeds.`;
    fill("result-empty", h("section", { class: "panel" }, h("p", { class: `state ${s === "failed" ? "error" : "empty"}`, id: "result-state" }, text)));
  }

  // --- result ---------------------------------------------------------------------------------
  function card(k, v, unit, title, id) {
    return h("div", { class: "card", title: title || null, id: id || null }, h("div", { class: "k" }, k), h("div", { class: "v" }, v, unit ? h("small", {}, ` ${unit}`) : null));
  }

  function renderSummary(res) {
    const v = res.validation;
    const f = res.fit;
    const red = v.before.mean > 0 ? 100 * (1 - v.after.mean / v.before.mean) : null;
    fill("summary-aside", `3D position error on ${v.n_poses} held-out poses (${RC.validationText(run)}), mm`);
    fill("summary-cards",
      card("before: nominal model", num(v.before.mean, 3), "mm mean", `nominal frames; RMS ${num(v.before.rms, 3)}, max ${num(v.before.max, 3)} mm`, "card-before"),
      v.registered ? card("frames registered", num(v.registered.mean, 3), "mm mean", `nominal kinematics with instrument→base and tool fitted; RMS ${num(v.registered.rms, 3)}, max ${num(v.registered.max, 3)} mm`, "card-registered") : null,
      card(`after: ${RC.runScheme(run)}`, num(v.after.mean, 3), "mm mean", null, "card-after-mean"),
      card("after RMS", num(v.after.rms, 3), "mm", null, "card-after-rms"),
      card("after p95", num(v.after.p95, 3), "mm"),
      card("after max", num(v.after.max, 3), "mm", null, "card-after-max"),
      card("mean reduction", red === null ? "—" : red.toFixed(1), "%", "1 − after mean / before mean"),
      card("fit RMS (identification poses)", num(f.rms_mm, 4), "mm", "residual RMS on the poses used to identify: not an accuracy figure"),
      card("iterations", String(f.iterations), f.converged ? "converged" : "NOT converged", null, "card-iterations"));
    fill("fit-warnings", (f.warnings || []).map((w) => h("p", { class: "state note" }, `Solver warning: ${w}`)),
      f.converged ? null : h("p", { class: "state error" }, "The solver did not report convergence: treat these parameters with suspicion."));
  }

  async function renderCompareLink() {
    const box = byId("compare-link-box");
    try {
      const all = (await api("/api/runs")).items;
      const key = run.validation_key;
      const same = all.filter((r) => r.status === "succeeded" && key && r.validation_key === key);
      if (!same.some((r) => r.id === run.id)) same.push(run);
      fill(box, h("a", { href: RC.compareHref(same.map((r) => r.id)), id: "compare-link", class: "compare-link" },
        same.length > 1 ? `Compare with the ${same.length - 1} other run(s) on the same validation poses (${same.filter((r) => r.id !== run.id).map(RC.runLabel).join(", ")}) →`
          : "Before / after histograms on the validation poses →"));
    } catch (e) {
      RC.showError(box, e, "GET /api/runs");
    }
  }

  function norms(errors) { return errors.map((e) => Math.hypot(e[0], e[1], e[2])); }

  /** Validation errors: a histogram of |e| before / after on log-spaced bins (plot-hist: bar
      traces, x = log10 of the bin centre on a linear axis labelled in mm, customdata = [lo, hi]
      mm), |e| per pose on a log axis (plot-residuals), and the after-residual components as
      per-axis histograms on shared symmetric bins (plot-residuals-xyz). */
  function renderResiduals(res) {
    const v = res.validation;
    const ids = v.pose_ids;
    const before = norms(v.errors_before_mm);
    const after = norms(v.errors_after_mm);
    const afterName = `after (${RC.runScheme(run)})`;
    const afterColor = RC.COLORS[run.scheme] || RC.COLORS.full;
    const legend = { orientation: "h", x: 0, y: 1.02, xanchor: "left", yanchor: "bottom" };
    const margin = { l: 62, r: 16, t: 40, b: 50 };
    const hoverBin = "%{fullData.name}<br>%{customdata[0]:.4g} … %{customdata[1]:.4g} mm: %{y} pose(s)<extra></extra>";

    const edges = RC.logBins(before.concat(after));
    const { ranges } = RC.binsOf(edges);
    const logEdges = edges.map(Math.log10);
    const mids = ranges.map(([lo, hi]) => (Math.log10(lo) + Math.log10(hi)) / 2);
    const widths = logEdges.slice(1).map((e, i) => e - logEdges[i]);
    const ticks = RC.logTicks(edges[0], edges[edges.length - 1]);
    const histCounts = { before: RC.countIn(before, edges), after: RC.countIn(after, edges) };
    RC.plot("plot-hist", [
      { type: "bar", name: "before (nominal)", x: mids, y: histCounts.before, width: widths, customdata: ranges,
        marker: { color: RC.alpha(RC.COLORS.before, 0.55), line: { color: RC.COLORS.before, width: 1 } }, hovertemplate: hoverBin },
      { type: "bar", name: afterName, x: mids, y: histCounts.after, width: widths, customdata: ranges,
        marker: { color: RC.alpha(afterColor, 0.55), line: { color: afterColor, width: 1.5 } }, hovertemplate: hoverBin },
    ], { barmode: "overlay", bargap: 0, legend, margin,
      xaxis: RC.axis("|e| (mm, log-spaced bins)", { zeroline: false, tickmode: "array", tickvals: ticks.tickvals.map(Math.log10), ticktext: ticks.ticktext, range: [logEdges[0], logEdges[logEdges.length - 1]] }),
      yaxis: RC.axis("poses per bin", { rangemode: "tozero" }) });
    fill("hist-csv", RC.csvButton("hist-csv-button", `run-${run.id}-histogram.csv`, () => ({
      header: ["bin_lo_mm", "bin_hi_mm", "before", "after"], rows: ranges.map((b, i) => [b[0], b[1], histCounts.before[i], histCounts.after[i]]) })));

    const flagged = window.RunOutliers.flaggedValidation(res);
    const marked = ids.map((id, i) => (flagged.has(id) ? i : -1)).filter((i) => i >= 0);
    RC.plot("plot-residuals", [
      { type: "scatter", mode: "markers+lines", name: "before (nominal)", x: ids, y: before, line: { color: RC.COLORS.before, width: 1 }, marker: { size: 5 }, hovertemplate: "%{x}: %{y:.4f} mm<extra>before</extra>" },
      { type: "scatter", mode: "markers+lines", name: afterName, x: ids, y: after, line: { color: afterColor, width: 1 }, marker: { size: 5 }, hovertemplate: "%{x}: %{y:.4f} mm<extra>after</extra>" },
      marked.length ? { type: "scatter", mode: "markers", name: `flagged outlier (z > ${res.outliers.threshold})`, x: marked.map((i) => ids[i]), y: marked.map((i) => after[i]),
        marker: { symbol: "x-thin-open", size: 13, color: "#b3261e", line: { width: 2.5, color: "#b3261e" } }, hovertemplate: "%{x}: %{y:.4f} mm<extra>flagged outlier</extra>" } : null,
    ].filter(Boolean), { xaxis: RC.axis("validation pose", { type: "category" }), yaxis: RC.logAxis("|e| (mm, log scale)", before.concat(after)), legend, margin });
    fill("residuals-csv", RC.csvButton("residuals-csv-button", `run-${run.id}-per-point-error.csv`, () => ({
      header: ["pose_id", "before_mm", "after_mm", "flagged"], rows: ids.map((id, i) => [id, before[i], after[i], flagged.has(id)]) })));

    const axes = ["x", "y", "z"];
    const colors = ["#c0392b", "#2e9e44", "#1f5fbf"];
    const comp = axes.map((_, k) => v.errors_after_mm.map((e) => e[k]));
    const xyzEdges = RC.linearBins(comp.flat(), { symmetric: true, maxBins: 40 });
    const xyz = RC.binsOf(xyzEdges);
    const xyzCounts = comp.map((c) => RC.countIn(c, xyzEdges));
    RC.plot("plot-residuals-xyz", axes.map((a, k) => ({
      type: "bar", name: `e${a}`, x: xyz.centers, y: xyzCounts[k], customdata: xyz.ranges, marker: { color: colors[k] }, hovertemplate: hoverBin })),
    { barmode: "group", bargap: 0.12, bargroupgap: 0.03, legend, margin,
      xaxis: RC.axis("e after, per axis (mm)", { range: [xyzEdges[0], xyzEdges[xyzEdges.length - 1]], zeroline: true }), yaxis: RC.axis("poses per bin", { rangemode: "tozero" }) });
    fill("residuals-xyz-aside", `e = measured − model on ${ids.length} validation poses; bins of ${RC.sig(xyzEdges[1] - xyzEdges[0], 3)} mm; the CSV has every pose`);
    fill("residuals-xyz-csv", RC.csvButton("residuals-xyz-csv-button", `run-${run.id}-residuals-after.csv`, () => ({
      header: ["pose_id", "ex_mm", "ey_mm", "ez_mm"], rows: ids.map((id, i) => [id, ...v.errors_after_mm[i]]) })));
  }

  function renderParams(res) {
    const comp = new Set(robot ? robot.compensable : []);
    const rows = res.parameters;   // in each row's unit (mm / deg), as the API sends them
    const showFixed = byId("params-show-fixed").checked;
    const shown = rows.filter((p) => showFixed || p.status === "fitted");
    const nFit = rows.filter((p) => p.status === "fitted").length;
    fill("params-box",
      h("p", { class: "hint" }, `${nFit} fitted, ${rows.length - nFit} fixed of ${rows.length} parameters in this scheme. Grey Δ: |Δ| ≤ 3σ.`),
      RC.table([
        { label: "parameter", render: (p) => h("code", {}, p.name) },
        { label: "unit", render: (p) => p.unit },
        { label: "status", render: (p) => h("span", { class: `badge st-${p.status}` }, p.status) },
        { label: "comp.", title: "controller-compensable", render: (p) => (comp.has(p.name) ? h("span", { class: "tag comp" }, "✓") : "") },
        { label: "nominal", num: true, render: (p) => num(p.nominal, p.unit === "deg" ? 4 : 3) },
        { label: "identified", num: true, render: (p) => num(p.identified, p.status === "fitted" ? RC.decimalsFor(p.sigma) : (p.unit === "deg" ? 4 : 3)) },
        { label: "Δ", num: true, render: (p) => {
          if (p.status !== "fitted") return h("span", { class: "muted" }, num(p.delta, 4));
          const strong = finite(p.sigma) && p.sigma > 0 && Math.abs(p.delta) > 3 * p.sigma;
          return h("span", { class: strong ? null : "muted" }, `${p.delta >= 0 ? "+" : ""}${num(p.delta, RC.decimalsFor(p.sigma))}`);
        } },
        { label: "σ", num: true, render: (p) => (p.status === "fitted" ? sig(p.sigma, 2) : "—") },
        { label: "|Δ|/σ", num: true, title: "significance of the change", render: (p) => (p.status === "fitted" && p.sigma > 0 ? num(Math.abs(p.delta) / p.sigma, 1) : "—") },
      ], shown, { id: "params-table", rowClass: (p) => (p.status === "fitted" ? null : "fixed") }));
    fill("params-csv", RC.csvButton("params-csv-button", `run-${run.id}-parameters.csv`, () => ({
      header: ["parameter", "unit", "status", "nominal", "identified", "delta", "sigma"],
      rows: rows.map((p) => [p.name, p.unit, p.status, p.nominal, p.identified, p.delta, p.sigma]) })));
  }

  const INDEX_TEXT = {
    O1: "(s₁⋯sₘ)^(1/m)/√poses — Borm & Menq",
    O2: "sₘ/s₁ — inverse condition number",
    O3: "sₘ — minimum singular value",
    O4: "sₘ²/s₁ — noise amplification",
    O5: "1/Σ(1/sᵢ) — A-optimality",
    condition_number: "s₁/sₘ",
  };

  function renderIdentifiability(res) {
    const a = res.identifiability;
    const b = res.identifiability_at_estimate;
    fill("identifiability-aside", `SVD of the column-scaled identification Jacobian (${a.n_poses} poses; angles scaled by ${num(a.length_scale_mm, 1)} mm): rank ${a.rank} of ${a.n_parameters} parameters`);
    const trace = (ident, name, color, dash) => {
      const s = ident.singular_values;
      return { type: "scatter", mode: "lines+markers", name, x: s.map((_, i) => i + 1), y: s.map((v) => (v > 0 ? v : null)),
        line: { color, dash: dash || "solid", width: 1.5 }, marker: { size: 5 }, hovertemplate: `s%{x} = %{y:.4g}<extra>${name}</extra>` };
    };
    const traces = [trace(a, "at the nominal model", "#1f5fbf")];
    if (b) traces.push(trace(b, "at the estimate", "#e07b00", "dot"));
    const zeros = a.singular_values.filter((v) => !(v > 0)).length;
    const n = a.singular_values.length;
    RC.plot("plot-singular", traces, {
      xaxis: RC.axis("index i (sorted)", { range: [0.5, n + 0.5], dtick: n > 20 ? 5 : 1 }), yaxis: RC.axis("singular value sᵢ (scaled)", { type: "log", exponentformat: "power" }),
      shapes: [{ type: "line", xref: "paper", x0: 0, x1: 1, y0: a.threshold, y1: a.threshold, line: { color: "#b3261e", dash: "dash", width: 1 } }],
      annotations: [{ xref: "paper", x: 1, y: Math.log10(a.threshold), yref: "y", text: `threshold ${sig(a.threshold, 3)}`, showarrow: false, xanchor: "right", yanchor: "bottom", font: { color: "#b3261e", size: 11 } },
        zeros ? { xref: "paper", yref: "paper", x: 1, y: 1, text: `${zeros} exactly zero (not drawn on log scale)`, showarrow: false, xanchor: "right", yanchor: "top", font: { size: 11, color: "#5f6878" } } : null].filter(Boolean),
      legend: { orientation: "h", y: 1.12 },
    });
    fill("singular-csv", RC.csvButton("singular-csv-button", `run-${run.id}-singular-values.csv`, () => ({
      header: ["index", "at_nominal", "at_estimate"], rows: a.singular_values.map((v, i) => [i + 1, v, b ? b.singular_values[i] : null]) })));

    const keys = ["O1", "O2", "O3", "O4", "O5", "condition_number"];
    fill("obs-indices", h("div", { class: "scroll" }, h("table", { class: "grid", id: "obs-table" },
      h("thead", {}, h("tr", {}, h("th", {}, "index"), h("th", {}, "definition"), h("th", { class: "num" }, "at nominal"), b ? h("th", { class: "num" }, "at estimate") : null)),
      h("tbody", {}, keys.map((k) => h("tr", { id: `obs-${k}` }, h("td", {}, k === "condition_number" ? "condition number" : k), h("td", { class: "muted wrap" }, INDEX_TEXT[k]),
        h("td", { class: "num" }, sig(a.indices[k], 4)), b ? h("td", { class: "num" }, sig(b.indices[k], 4)) : null)),
        h("tr", {}, h("td", {}, "rank"), h("td", { class: "muted wrap" }, `singular values above the threshold ${sig(a.threshold, 3)} (noise σ ${sig(a.noise_mm, 3)} mm)`),
          h("td", { class: "num" }, `${a.rank} / ${a.n_parameters}`), b ? h("td", { class: "num" }, `${b.rank} / ${b.n_parameters}`) : null)))),
    h("p", { class: "hint" }, `Indices over the ${a.fitted.length} fitted columns (sₘ the smallest of them); larger O1–O5 and a smaller condition number mean a better-conditioned campaign.`));

    fill("redundant-list", a.redundant.length
      ? h("div", { class: "scroll" }, RC.table([
        { label: "parameter", render: (r) => h("code", {}, r.parameter) },
        { label: "≡ combination", cls: "wrap", render: (r) => h("code", {}, r.text.split("≡").slice(1).join("≡").trim() || r.combination.join(", ")) },
      ], a.redundant, { id: "redundant-table" }))
      : h("p", { class: "state empty" }, "None: no parameter is a combination of the others for this campaign."));
    fill("unobservable-list", a.unobservable.length
      ? h("div", { id: "unobservable-tags" }, a.unobservable.map((n) => h("span", { class: "tag" }, n)),
        h("p", { class: "hint" }, "Do not move the measured point at all: fixed at nominal."))
      : h("p", { class: "state empty" }, "None."));
    fill("null-space-list", (a.null_space || []).length
      ? h("details", {}, h("summary", {}, `${a.null_space.length} direction(s) below the threshold, as parameter combinations`),
        h("ul", { class: "plain", id: "null-space" }, a.null_space.map((d) => h("li", {}, h("code", {}, d.text)))))
      : h("p", { class: "state empty" }, "None."));
  }

  /** LM's cost history (fit.history: ½Σr² at each Jacobian evaluation, i.e. at each point the
      solver accepted — rejected trial steps are not recorded). A rise can only be the start of
      a new solve (a re-solve after fixing parameters): drawn in red and labelled. */
  function renderHistory(res) {
    const hist = res.fit.history || [];
    if (!hist.length) { RC.empty("plot-history", "No iteration history recorded."); return; }
    const steps = hist.map((_, i) => i + 1);
    const rose = hist.map((c, i) => i > 0 && c > hist[i - 1] * (1 + 1e-9));
    let big = -1;
    hist.forEach((c, i) => { if (i > 0 && c > 0 && (big < 0 || hist[i - 1] / c > hist[big - 1] / hist[big])) big = i; });
    const ratio = big > 0 ? hist[big - 1] / hist[big] : 1;
    const notes = rose.flatMap((r, i) => (r ? [{ x: i + 1, y: Math.log10(hist[i]), text: "cost rose: a new solve starts", showarrow: true, arrowhead: 2, ax: 0, ay: -28, font: { size: 10.5, color: "#b3261e" } }] : []));
    if (ratio >= 3) notes.push({ x: big + 1, y: Math.log10(hist[big]), text: `cost ÷${RC.sig(ratio, 2)} in one step`, showarrow: true, arrowhead: 2, ax: 40, ay: -30, font: { size: 10.5, color: "#5f6878" } });
    RC.plot("plot-history", [{ type: "scatter", mode: "lines+markers", name: "cost", x: steps, y: hist, line: { color: "#1f5fbf" },
      marker: { size: 7, color: rose.map((r) => (r ? "#b3261e" : "#1f5fbf")), symbol: rose.map((r) => (r ? "triangle-up" : "circle")) },
      customdata: rose.map((r) => (r ? "cost rose: the start of a new solve" : "accepted step")),
      hovertemplate: "evaluation %{x}: %{y:.6g} mm²<br>%{customdata}<extra></extra>" }],
    { xaxis: RC.axis("Jacobian evaluation (a point LM accepted)", hist.length <= 20 ? { dtick: 1 } : {}),
      yaxis: RC.logAxis("cost ½Σr² (mm², log scale)", hist.filter((c) => c > 0)), showlegend: false, annotations: notes });
    const rises = rose.filter(Boolean).length;
    fill("history-note", h("p", { class: "hint", id: "history-hint" },
      `Each point is the cost at a point Levenberg–Marquardt accepted: it evaluates the Jacobian only there, so the trial steps it rejected (whose cost rose) are not in this history; the trust region grows and shrinks between these points. `,
      run.scheme === "frames" ? "" : "The solve runs in stages: first the base and tool frames alone (the \u201cframes registered\u201d model), then this scheme's parameters from there — a steep drop is usually where the scheme's own parameters start to move, not a jump of the solver (the result does not record where the stages meet). ",
      rises ? `${rises} rise(s), in red: a new solve started there (parameters that lost observability were fixed and the fit repeated).` : "The cost never rose.",
      ` ${hist.length} evaluations; ${res.fit.converged ? "converged" : "NOT converged"}.`));
    fill("history-csv", RC.csvButton("history-csv-button", `run-${run.id}-history.csv`, () => ({ header: ["evaluation", "cost_mm2"], rows: hist.map((c, i) => [i + 1, c]) })));
  }

  function setupTargets() {
    const form = byId("targets-form");
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.submitting(form, byId("targets-error"), async () => {
        const file = byId("targets-file").files[0];
        if (!file) throw new Error("targets: choose a CSV file");
        const fd = new FormData();
        fd.append("file", file, file.name);
        fd.append("length_unit", byId("targets-length-unit").value);
        fd.append("angle_unit", byId("targets-angle-unit").value);
        const text = await api(`/api/runs/${run.id}/compensated-targets`, { method: "POST", form: fd, accept: "text/csv" });
        RC.download(`run-${run.id}-compensated-targets.csv`, text);
      });
    });
  }

  function renderResult() {
    const res = run.result;
    RC.clear("result-empty");
    byId("result").hidden = false;
    renderSummary(res);
    renderCompareLink();
    renderResiduals(res);
    window.RunOutliers.render(run);
    renderParams(res);
    byId("params-show-fixed").addEventListener("change", () => renderParams(res));
    renderIdentifiability(res);
    renderHistory(res);
    setupTargets();
    return window.RunController.render(run);
  }

  // --- 3D view (run-viewer.js) -----------------------------------------------------------------
  const renderViewer = () => window.RunViewer.render(runId);

  // --- load -----------------------------------------------------------------------------------
  async function load() {
    try {
      run = await api(`/api/runs/${runId}`);
    } catch (e) {
      RC.showError("run-head", e, `Run #${runId}`);
      RC.empty("job-box", "Not available: the run could not be read.");
      RC.empty("viewer-box", "Not available.");
      return;
    }
    await RC.schemesReady;
    try { robot = RC.useRobots([await api(`/api/robots/${run.robot_id}`)])[0]; } catch (e) { robot = null; }
    document.title = `Run ${run.id} (${RC.runScheme(run)}) · robocal`;
    renderHead();
    await renderViewer();
    await followJob();
    // a run started from the page had no result when the page loaded: now it may
    if (byId("viewer-frame") === null) await renderViewer();
  }

  load().finally(RC.ready);
})();
