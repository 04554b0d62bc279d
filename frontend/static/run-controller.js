/* The run page's "Load into the controller" section (window.RunController.render(run)): the
   files a controller loads (GET /api/runs/{id}/exports, the run's own profile's first; the
   ones its writer refuses greyed with the reason) and the parameter table in the
   controller's names (GET /api/runs/{id}/controller-table), rows whose change is below 3σ
   marked "< 3σ" (not significant on this campaign), with a CSV of the table. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, fill, num } = RC;
  const WEAK_TITLE = "|Δ| < 3σ: not significant on this campaign (the change is within the identification's noise)";

  function exportItem(x, run) {
    const own = run.controller && (x.name === run.controller || x.name.startsWith(`${run.controller}-`));
    const href = /^https?:/.test(x.url || "") ? x.url : RC.url(x.url || "");
    if (!x.available) {
      return h("li", { class: "unavailable", dataset: { export: x.name }, title: x.reason || "not available for this run" },
        h("span", { class: "muted" }, x.title), " ", h("code", { class: "muted" }, x.filename || x.name),
        h("span", { class: "hint" }, ` — not available: ${x.reason || "no reason given"}`));
    }
    return h("li", { dataset: { export: x.name } },
      h("a", { id: `export-${x.name}`, href, download: x.filename || null }, x.title), " ", h("code", {}, x.filename),
      h("span", { class: "hint" }, ` (${x.media_type})`), own ? [" ", h("span", { class: "tag comp", title: "the file of this robot's controller profile" }, run.controller)] : null);
  }

  function decimals(r) { return r.sigma ? RC.decimalsFor(r.sigma) : (r.unit === "deg" ? 5 : 4); }

  function controllerTable(t) {
    const rows = t.rows || [];
    const weak = (r) => r.below_3sigma === true;
    return RC.table([
      { label: "parameter", title: "the controller's name", render: (r) => h("code", {}, r.name) },
      { label: "robocal", render: (r) => h("code", { class: "muted" }, r.robocal_name) },
      { label: "unit", render: (r) => r.unit },
      { label: "nominal", num: true, render: (r) => num(r.nominal, r.unit === "deg" ? 5 : 4) },
      { label: "calibrated", num: true, render: (r) => num(r.calibrated, decimals(r)) },
      { label: "Δ", num: true, title: "calibrated − nominal", render: (r) => `${r.delta >= 0 ? "+" : ""}${num(r.delta, decimals(r))}` },
      { label: "σ", num: true, title: "1 standard deviation of the identified value (— when not identified)", render: (r) => (r.sigma === null || r.sigma === undefined ? "—" : RC.sig(r.sigma, 2)) },
      { label: "|Δ|/σ", num: true, render: (r) => (r.sigma ? num(Math.abs(r.delta) / r.sigma, 1) : "—") },
      { label: "", render: (r) => (weak(r) ? h("span", { class: "tag weak", title: WEAK_TITLE }, "< 3σ") : "") },
    ], rows, { id: "controller-table", empty: "This run gives the controller no parameter table.", rowClass: (r) => (weak(r) ? "weak" : null) });
  }

  async function render(run) {
    const [ex, ct] = await Promise.allSettled([api(`/api/runs/${run.id}/exports`), api(`/api/runs/${run.id}/controller-table`)]);
    if (ex.status === "fulfilled") {
      fill("exports", ex.value.items.map((x) => exportItem(x, run)));
    } else {
      RC.showError("exports", ex.reason, "GET exports");
    }
    if (ct.status === "rejected") { RC.showError("controller-box", ct.reason, "GET controller-table"); return; }
    const t = ct.value;
    const weak = (t.rows || []).filter((r) => r.below_3sigma === true).length;
    fill("controller-aside", `${t.controller_title || t.controller} (${t.controller}), scheme ${t.scheme_label || RC.runScheme(run)}`);
    fill("controller-table-aside", `${(t.rows || []).length} rows in the controller's names, mm / deg; ${weak} change(s) below 3σ, marked "< 3σ": not significant on this campaign; σ "—": not identified by this scheme`);
    fill("controller-box", controllerTable(t));
    fill("controller-csv", RC.csvButton("controller-csv-button", `run-${run.id}-${t.controller}-table.csv`, () => ({
      header: ["name", "robocal_name", "unit", "nominal", "calibrated", "delta", "sigma", "below_3sigma"],
      rows: (t.rows || []).map((r) => [r.name, r.robocal_name, r.unit, r.nominal, r.calibrated, r.delta, r.sigma,
        r.below_3sigma === null || r.below_3sigma === undefined ? "" : (r.below_3sigma ? 1 : 0)]),
    })));
  }

  window.RunController = { render };
})();
