/* ISO 9283 page: AP and RP per commanded point from GET /api/campaigns/{id}/iso9283
   (table + bar chart, plot id plot-iso with traces named "AP" and "RP"); 422 when the
   campaign has no cycle data is shown in #iso-error. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, num } = RC;
  const campaignId = Number(byId("page").dataset.campaignId);

  async function load() {
    let campaign = null;
    try {
      campaign = await api(`/api/campaigns/${campaignId}`);
      fill("iso-head", h("h1", {}, "ISO 9283 pose accuracy and repeatability ", h("span", { class: "sub" }, "campaign "),
        link(`/campaigns/${campaignId}`, `#${campaignId} ${campaign.name}`)),
      h("div", { class: "meta" }, h("span", {}, h("b", {}, "poses"), String(campaign.n_poses)), h("span", {}, h("b", {}, "status"), RC.badge(campaign.status)),
        h("span", {}, h("b", {}, "instrument"), campaign.instrument.replace("_", " "))));
      document.title = `ISO 9283 — ${campaign.name} · robocal`;
    } catch (e) {
      RC.showError("iso-error", e, `Campaign #${campaignId}`);
      return;
    }
    let res;
    try {
      res = await api(`/api/campaigns/${campaignId}/iso9283`);
    } catch (e) {
      fill("iso-error", RC.errorBox(e, "No ISO 9283 result"),
        e.status === 422 ? h("p", { class: "hint" }, "ISO 9283 needs repeated cycles to the same commanded points: upload a CSV with ",
          h("code", {}, "cycle"), " and ", h("code", {}, "target"), " columns (map them in the upload form of the ", link(`/campaigns/${campaignId}`, "campaign page"), ").") : null);
      return;
    }
    RC.clear("iso-error");
    const pts = res.points || [];
    if (!pts.length) { RC.empty("iso-error", "The API returned no commanded point."); return; }
    byId("iso-result").hidden = false;
    const orient = pts.some((p) => Array.isArray(p.AP_abc));
    const worstAP = pts.reduce((a, b) => (b.AP > a.AP ? b : a));
    const worstRP = pts.reduce((a, b) => (b.RP > a.RP ? b : a));
    fill("iso-cards",
      h("div", { class: "card", id: "iso-ap-max" }, h("div", { class: "k" }, "AP max (worst point)"), h("div", { class: "v" }, num(res.AP_max, 4), h("small", {}, ` mm · point ${worstAP.point_id}`))),
      h("div", { class: "card", id: "iso-rp-max" }, h("div", { class: "k" }, "RP max (worst point)"), h("div", { class: "v" }, num(res.RP_max, 4), h("small", {}, ` mm · point ${worstRP.point_id}`))),
      h("div", { class: "card" }, h("div", { class: "k" }, "commanded points"), h("div", { class: "v" }, String(pts.length))),
      h("div", { class: "card" }, h("div", { class: "k" }, "cycles per point"), h("div", { class: "v" }, [...new Set(pts.map((p) => p.n_cycles))].join(" / "))));
    const labels = pts.map((p) => `P${p.point_id}`);
    RC.plot("plot-iso", [
      { type: "bar", name: "AP", x: labels, y: pts.map((p) => p.AP), offsetgroup: "AP", yaxis: "y", marker: { color: "#1f5fbf" }, hovertemplate: "%{x}: AP %{y:.4f} mm<extra></extra>" },
      { type: "bar", name: "RP", x: labels, y: pts.map((p) => p.RP), offsetgroup: "RP", yaxis: "y2", marker: { color: "#e07b00" }, hovertemplate: "%{x}: RP %{y:.4f} mm<extra></extra>" },
    ], { barmode: "group", xaxis: RC.axis("commanded point", { type: "category" }),
      yaxis: RC.axis("AP (mm)", { rangemode: "tozero", title: { text: "AP (mm)", font: { color: "#1f5fbf" } } }),
      yaxis2: RC.axis("RP (mm)", { rangemode: "tozero", overlaying: "y", side: "right", showgrid: false, title: { text: "RP (mm), right axis", font: { color: "#e07b00" } } }),
      margin: { l: 62, r: 70, t: 30, b: 50 }, legend: { orientation: "h", y: 1.12 } });
    fill("iso-plot-csv", RC.csvButton("iso-plot-csv-button", `campaign-${campaignId}-iso9283-ap-rp.csv`, () => ({
      header: ["point_id", "AP_mm", "RP_mm"], rows: pts.map((p) => [p.point_id, p.AP, p.RP]) })));
    const xyz = (v, i) => (Array.isArray(v) ? num(v[i], 3) : "—");
    const cols = [
      { label: "point", num: true, render: (p) => p.point_id },
      { label: "cycles", num: true, render: (p) => p.n_cycles },
      { label: "commanded x", num: true, render: (p) => xyz(p.commanded, 0) },
      { label: "y", num: true, render: (p) => xyz(p.commanded, 1) },
      { label: "z", num: true, render: (p) => xyz(p.commanded, 2) },
      { label: "AP", num: true, render: (p) => num(p.AP, 4) },
      { label: "APx", num: true, render: (p) => num(p.AP_x, 4) },
      { label: "APy", num: true, render: (p) => num(p.AP_y, 4) },
      { label: "APz", num: true, render: (p) => num(p.AP_z, 4) },
      { label: "RP", num: true, render: (p) => num(p.RP, 4) },
      { label: "l̄", num: true, title: "mean distance to the barycentre", render: (p) => num(p.l_mean, 4) },
      { label: "S_l", num: true, title: "standard deviation of that distance", render: (p) => num(p.S_l, 4) },
    ];
    const angle = (res.units || {}).angle || "deg";   // the API's unit of AP_abc / RP_abc
    if (orient) {
      ["a", "b", "c"].forEach((k, i) => cols.push({ label: `AP${k} (${angle})`, num: true, render: (p) => xyz(p.AP_abc, i) }));
      ["a", "b", "c"].forEach((k, i) => cols.push({ label: `RP${k} (${angle})`, num: true, render: (p) => xyz(p.RP_abc, i) }));
    }
    fill("iso-table-box", RC.table(cols, pts, { id: "iso-table" }),
      h("p", { class: "hint" }, `Positions, AP, RP, l̄ and S_l in mm. Commanded point: ${res.commanded || "as the API computes it"}.`));
    fill("iso-csv", RC.csvButton("iso-csv-button", `campaign-${campaignId}-iso9283.csv`, () => {
      const header = ["point_id", "n_cycles", "commanded_x_mm", "commanded_y_mm", "commanded_z_mm", "barycentre_x_mm", "barycentre_y_mm", "barycentre_z_mm",
        "AP_mm", "AP_x_mm", "AP_y_mm", "AP_z_mm", "RP_mm", "l_mean_mm", "S_l_mm"];
      if (orient) header.push(...["AP_a", "AP_b", "AP_c", "RP_a", "RP_b", "RP_c"].map((k) => `${k}_${angle}`));
      return { header, rows: pts.map((p) => {
        const row = [p.point_id, p.n_cycles, ...(p.commanded || [null, null, null]), ...(p.barycentre || [null, null, null]), p.AP, p.AP_x, p.AP_y, p.AP_z, p.RP, p.l_mean, p.S_l];
        if (orient) row.push(...(p.AP_abc || [null, null, null]), ...(p.RP_abc || [null, null, null]));
        return row;
      }) };
    }));
  }

  load().finally(RC.ready);
})();
