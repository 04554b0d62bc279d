/* Campaign page: header (close), 3D scatter of the measured points, the nominal model's error
   (from runs), start-a-run form, CSV upload with a client-side preview and column map, and the
   paginated point table. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, num, badge } = RC;
  const campaignId = Number(byId("page").dataset.campaignId);
  const SCATTER_MAX = 20000;
  const PREVIEW_BYTES = 65536;
  const PREVIEW_ROWS = 6;
  const OPTIONAL_FIELDS = ["rx", "ry", "rz", "id", "weight", "cycle", "target"];

  let campaign = null;
  let robot = null;
  let robots = [];
  let campaigns = [];
  let runs = [];
  let offset = 0;
  let preview = null;   // {header, rows, delimiter, truncated}

  // --- header ----------------------------------------------------------------------------
  function simulatedText(meta) {
    const s = meta && meta.simulated;
    if (!s) return null;
    const inst = s.instrument || {};
    return `simulated: ${inst.kind || "tracker"}, ${inst.noise || "gaussian"} noise σ ${inst.position_sigma_mm} mm` +
      (inst.rotation_sigma_rad ? ` / ${num(inst.rotation_sigma_rad * RC.RAD2DEG, 4)} deg` : "") +
      `; parameter errors σ ${s.errors ? `${s.errors.length_mm} mm, ${s.errors.angle_deg} deg` : "?"}; seed ${s.seed}` +
      (s.poses ? `; ${s.poses}` : "");
  }

  function renderHead() {
    const c = campaign;
    const units = c.units || {};
    const closeBtn = c.status === "open" && !(c.meta && c.meta.simulated)
      ? h("button", { type: "button", id: "campaign-close", title: "after closing, the measurements are immutable", onclick: closeCampaign }, "Close campaign")
      : null;
    fill("campaign-head",
      h("h1", {}, `${c.name} `, badge(c.status)),
      h("div", { class: "meta" },
        h("span", {}, h("b", {}, "id"), `#${c.id}`),
        h("span", {}, h("b", {}, "robot"), link(`/robots/${c.robot_id}`, robot ? `#${robot.id} ${robot.name} v${robot.version}` : `#${c.robot_id}`)),
        h("span", {}, h("b", {}, "instrument"), c.instrument.replace("_", " ")),
        h("span", { id: "campaign-poses" }, h("b", {}, "poses"), String(c.n_poses)),
        h("span", {}, h("b", {}, "data"), c.has_orientation ? "pose (position + orientation)" : "position only"),
        h("span", {}, h("b", {}, "declared units"), Object.keys(units).length ? Object.entries(units).map(([k, v]) => `${k} ${v}`).join(", ") : "none yet"),
        h("span", {}, h("b", {}, "created"), RC.date(c.created_at)),
        c.closed_at ? h("span", {}, h("b", {}, "closed"), RC.date(c.closed_at)) : null,
        link(`/campaigns/${c.id}/iso`, "ISO 9283 AP / RP →", { id: "iso-link" }),
        closeBtn),
      c.frame_notes ? h("p", { class: "hint" }, h("b", {}, "Frame notes: "), c.frame_notes) : null,
      simulatedText(c.meta) ? h("p", { class: "hint" }, simulatedText(c.meta)) : null,
      h("div", { id: "campaign-error" }));
  }

  async function closeCampaign() {
    if (!window.confirm(`Close campaign #${campaignId}? Its measurements become immutable.`)) return;
    try {
      campaign = await api(`/api/campaigns/${campaignId}/close`, { method: "POST" });
      renderHead();
      renderUploadState();
    } catch (e) {
      RC.showError("campaign-error", e, "Close");
    }
  }

  // --- point table ----------------------------------------------------------------------------
  function limit() { return Number(byId("points-limit").value); }

  async function loadPage(newOffset) {
    const box = byId("points-box");
    try {
      const page = await api(`/api/campaigns/${campaignId}/measurements?offset=${newOffset}&limit=${limit()}`);
      offset = newOffset;
      const n = page.count;
      byId("points-range").textContent = n ? `rows ${offset + 1}–${offset + page.items.length} of ${n}` : "0 rows";
      byId("points-prev").disabled = offset <= 0;
      byId("points-next").disabled = offset + page.items.length >= n;
      if (!n) {
        RC.empty(box, campaign && campaign.status === "open" ? "No measurements yet: upload a CSV with the form above." : "This campaign holds no measurements.");
        return;
      }
      const nj = page.items[0].q_deg.length;
      const joints = (robot && robot.robot_file.joints) || [];
      const cols = [
        { label: "seq", num: true, render: (m) => m.seq },
        { label: "pose id", render: (m) => h("code", {}, m.pose_id) },
      ];
      for (let j = 0; j < nj; j++) {
        const unit = (joints[j] || {}).type === "prismatic" ? "mm" : "°";
        cols.push({ label: `q${j + 1} (${unit})`, num: true, render: (m) => num(m.q_deg[j], 3) });
      }
      cols.push({ label: "x (mm)", num: true, render: (m) => num(m.x_mm, 3) },
        { label: "y (mm)", num: true, render: (m) => num(m.y_mm, 3) },
        { label: "z (mm)", num: true, render: (m) => num(m.z_mm, 3) });
      if (campaign && campaign.has_orientation) {
        cols.push({ label: "rotation", render: (m) => (m.rotation ? h("span", { title: `R (row-major): ${m.rotation.map((v) => v.toFixed(6)).join(" ")}` }, "R ✓") : "—") });
      }
      cols.push({ label: "weight", num: true, render: (m) => (m.weight === null ? "—" : RC.sig(m.weight, 4)) },
        { label: "cycle", num: true, render: (m) => m.cycle }, { label: "target", num: true, render: (m) => m.target });
      fill(box, RC.table(cols, page.items, { id: "points-table" }));
    } catch (e) {
      RC.showError(box, e, "GET measurements");
    }
  }

  // --- nominal error from runs, 3D scatter --------------------------------------------------
  function relatedRuns() {
    return runs.filter((r) => r.campaign_id === campaignId || r.validation_campaign_id === campaignId);
  }

  /** The latest succeeded run whose validation poses are poses of this campaign (for colouring). */
  function runWithOwnPoses() {
    return relatedRuns().filter((r) => r.status === "succeeded" && r.summary &&
      (r.validation_campaign_id === campaignId || (r.validation_campaign_id === null && r.campaign_id === campaignId))).pop();
  }

  function statsRows(v) {
    const rows = [["nominal frames", v.before]];
    if (v.registered) rows.push(["frames registered", v.registered]);
    return rows;
  }

  function renderBefore() {
    const related = relatedRuns();
    const done = related.filter((r) => r.status === "succeeded" && r.summary && r.summary.validation);
    const box = byId("before-box");
    if (!done.length) {
      RC.empty(box, related.length
        ? `Not available yet: the nominal model's error is computed by a run, and none has succeeded (${related.map((r) => `#${r.id} ${r.status}`).join(", ")}).`
        : "Not available: no run uses this campaign yet. The nominal model's error is computed by a run, on its validation poses (held out from identification) — start one with the form below.");
    } else {
      const run = runWithOwnPoses() || done[done.length - 1];
      const v = run.summary.validation;
      const own = run.validation_campaign_id === campaignId || (run.validation_campaign_id === null && run.campaign_id === campaignId);
      fill(box,
        h("p", { class: "hint" }, `From `, link(`/runs/${run.id}`, RC.runLabel(run)), `: ${v.n_poses} validation poses of ${RC.validationText(run)}`,
          own ? "." : " (not this campaign's poses: this campaign identified the run)."),
        RC.table([
          { label: "nominal model", render: (r) => r[0] },
          { label: "mean", num: true, render: (r) => num(r[1].mean, 3) },
          { label: "RMS", num: true, render: (r) => num(r[1].rms, 3) },
          { label: "std", num: true, render: (r) => num(r[1].std, 3) },
          { label: "max", num: true, render: (r) => num(r[1].max, 3) },
          { label: "p95", num: true, render: (r) => num(r[1].p95, 3) },
          { label: "MAE x", num: true, render: (r) => num(r[1].mae_x, 3) },
          { label: "MAE y", num: true, render: (r) => num(r[1].mae_y, 3) },
          { label: "MAE z", num: true, render: (r) => num(r[1].mae_z, 3) },
        ], statsRows(v), { id: "before-table" }),
        h("p", { class: "hint" }, "All in mm. Nominal frames: base and tool as the robot file gives them. Frames registered: only instrument→base and tool fitted, the error that calibration proper has to remove."));
    }
    const groups = RC.comparableGroups(related);
    fill("campaign-runs", RC.table([
      { label: "run", render: (r) => link(`/runs/${r.id}`, RC.runLabel(r)) },
      { label: "role", render: (r) => (r.campaign_id === campaignId ? "identification" : "validation") },
      { label: "status", render: (r) => badge(r.status) },
      { label: "after RMS (mm)", num: true, render: (r) => (r.summary && r.summary.validation ? num(r.summary.validation.after.rms, 3) : "—") },
    ], related.slice().reverse(), { id: "campaign-runs-table", empty: "No run yet." }),
    groups.map((g) => h("p", {}, h("a", { href: RC.compareHref(g.runs.map((r) => r.id)), class: "compare-link" }, `Compare ${g.runs.map(RC.runLabel).join(", ")} on ${g.text} →`))));
  }

  async function allPoints() {
    const out = [];
    let count = 0;
    let after = -1;   // keyset cursor: each page starts after the last seq of the previous one
    while (after !== null && out.length < SCATTER_MAX) {
      const page = await api(`/api/campaigns/${campaignId}/measurements?after_seq=${after}&limit=1000`);
      count = page.count;
      out.push(...page.items);
      after = page.next_after_seq;
    }
    return { points: out, count };
  }

  async function renderScatter() {
    const el = byId("plot-points3d");
    let data;
    try { data = await allPoints(); } catch (e) { RC.showError(el, e, "GET measurements"); return; }
    const { points, count } = data;
    if (!points.length) { RC.empty(el, "No measured points yet."); fill("workspace-csv"); return; }
    const run = runWithOwnPoses();
    const err = new Map();
    if (run) {
      // the per-pose errors are in the run's result: the run list carries summaries only
      let v;
      try { v = (await api(`/api/runs/${run.id}`)).result.validation; } catch (e) { RC.showError(el, e, `GET run #${run.id}`); return; }
      v.pose_ids.forEach((id, i) => { const e = v.errors_before_mm[i]; err.set(id, Math.hypot(e[0], e[1], e[2])); });
    }
    const withErr = points.filter((p) => err.has(p.pose_id));
    const rest = points.filter((p) => !err.has(p.pose_id));
    const traces = [];
    const xyz = (ps) => ({ x: ps.map((p) => p.x_mm), y: ps.map((p) => p.y_mm), z: ps.map((p) => p.z_mm), text: ps.map((p) => p.pose_id) });
    if (rest.length) {
      traces.push(Object.assign({ type: "scatter3d", mode: "markers", name: run ? "identification poses" : "measured points",
        marker: { size: 3, color: "#1f5fbf", opacity: 0.8 }, hovertemplate: "%{text}<br>x %{x:.3f} mm<br>y %{y:.3f} mm<br>z %{z:.3f} mm<extra></extra>" }, xyz(rest)));
    }
    if (withErr.length) {
      traces.push(Object.assign({ type: "scatter3d", mode: "markers", name: `validation poses (run #${run.id})`,
        customdata: withErr.map((p) => err.get(p.pose_id)),
        marker: { size: 4, color: withErr.map((p) => err.get(p.pose_id)), colorscale: [[0, "#2e7d32"], [0.5, "#f9a825"], [1, "#b3261e"]], cmin: 0, showscale: true,
          colorbar: { title: { text: "|e| nominal<br>(mm)" }, thickness: 12, len: 0.7 } },
        hovertemplate: "%{text}<br>x %{x:.3f} mm<br>y %{y:.3f} mm<br>z %{z:.3f} mm<br>nominal-model error %{customdata:.3f} mm<extra></extra>" }, xyz(withErr)));
    }
    byId("workspace-aside").textContent = `${points.length}${count > points.length ? ` of ${count}` : ""} points in the instrument frame, mm` +
      (run ? `; colour: nominal-model error from run #${run.id}` : relatedRuns().length
        ? "; no per-point error: no succeeded run validated on these poses" : "; no run yet, so no per-point error");
    fill(el);
    RC.plot(el, traces, {
      margin: { l: 0, r: 0, t: 10, b: 0 }, showlegend: traces.length > 1, legend: { x: 0, y: 1 },
      scene: { aspectmode: "data", xaxis: { title: { text: "x (mm)" } }, yaxis: { title: { text: "y (mm)" } }, zaxis: { title: { text: "z (mm)" } } },
    });
    fill("workspace-csv", RC.csvButton("points3d-csv", `campaign-${campaignId}-points.csv`, () => ({
      header: ["pose_id", "x_mm", "y_mm", "z_mm", "nominal_error_mm"],
      rows: points.map((p) => [p.pose_id, p.x_mm, p.y_mm, p.z_mm, err.has(p.pose_id) ? err.get(p.pose_id) : null]),
    })));
  }

  // --- start a run ----------------------------------------------------------------------------
  function setupRunForm() {
    const form = byId("run-form");
    const n = robot ? robot.n_joints : null;
    const lineage = robots.filter((r) => robot && r.lineage_id === robot.lineage_id);
    RC.options(byId("run-robot"), (lineage.length ? lineage : robots.filter((r) => r.id === campaign.robot_id))
      .map((r) => [r.id, `#${r.id} ${r.name} v${r.version}${r.id === campaign.robot_id ? " (campaign's)" : ""}`]), campaign.robot_id);
    const robotJoints = new Map(robots.map((r) => [r.id, r.n_joints]));
    const others = campaigns.filter((c) => c.id !== campaignId && c.n_poses > 0 && (n === null || robotJoints.get(c.robot_id) === n));
    const sel = byId("run-validation-select");
    if (others.length) {
      RC.options(sel, others.slice().reverse().map((c) => [c.id, `#${c.id} ${c.name} (${c.n_poses} poses)`]));
      const sameRobot = others.filter((c) => c.robot_id === campaign.robot_id && c.id > campaignId);
      if (sameRobot.length) sel.value = String(sameRobot[0].id);
    } else {
      RC.options(sel, [["", "no other campaign with poses"]]);
      byId("run-validation-campaign").disabled = true;
    }
    const sync = () => {
      const useCampaign = byId("run-validation-campaign").checked;
      sel.disabled = !useCampaign;
      byId("run-split-fraction").disabled = useCampaign;
      byId("run-split-seed").disabled = useCampaign;
    };
    form.querySelectorAll("input[name=validation]").forEach((r) => r.addEventListener("change", sync));
    sync();
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.submitting(form, byId("run-error"), async () => {
        const body = { robot_id: Number(byId("run-robot").value), campaign_id: campaignId, scheme: byId("run-scheme").value,
          options: { loss: byId("run-loss").value } };
        const noise = byId("run-noise").value;
        if (noise !== "") body.options.noise_mm = Number(noise);
        if (byId("run-validation-campaign").checked) {
          if (!sel.value) throw new Error("validation campaign: choose one, or use a split of this campaign");
          body.validation_campaign_id = Number(sel.value);
        } else {
          body.split = { fraction: Number(byId("run-split-fraction").value), seed: Number(byId("run-split-seed").value || 0) };
        }
        const started = await api("/api/runs", { method: "POST", json: body });
        window.location.href = RC.url(`/runs/${started.run.id}`);
      });
    });
    // the button stays disabled (template) until the handler above is attached: a click
    // before that would submit the form natively to this page
    if (campaign.n_poses) {
      byId("run-submit").disabled = false;
    } else {
      fill("run-error", h("p", { class: "state note" }, "This campaign has no poses yet: upload measurements before starting a run."));
    }
    form.dataset.ready = "1";
  }

  // --- upload ---------------------------------------------------------------------------------
  function renderUploadState() {
    const form = byId("upload-form");
    const sim = campaign.meta && campaign.meta.simulated;
    if (campaign.status === "closed" || sim) {
      form.hidden = true;
      const why = sim
        ? ["Simulated campaign: its simulation job fills and closes it, so uploads are refused. Create a new campaign for measured data."]
        : ["Closed", campaign.closed_at ? [" on ", RC.date(campaign.closed_at)] : "", ": its measurements are immutable. Create a new campaign to add data."];
      fill("upload-closed", h("p", { class: "state note", id: "upload-disabled" }, why));
    } else {
      form.hidden = false;
      RC.clear("upload-closed");
    }
    // an open campaign is waiting for data: its upload form comes first
    byId("upload-panel").style.order = form.hidden ? "" : "-1";
  }

  function splitCsvLine(line, sep) {
    const out = [];
    let cur = "";
    let quoted = false;
    for (let i = 0; i < line.length; i++) {
      const ch = line[i];
      if (quoted) {
        if (ch === '"' && line[i + 1] === '"') { cur += '"'; i++; }
        else if (ch === '"') quoted = false;
        else cur += ch;
      } else if (ch === '"') quoted = true;
      else if (ch === sep) { out.push(cur.trim()); cur = ""; }
      else cur += ch;
    }
    out.push(cur.trim());
    return out;
  }

  function chosenDelimiter(firstLine) {
    const d = byId("upload-delimiter").value;
    if (d === "tab") return "\t";
    if (d) return d;
    const count = (s) => firstLine.split(s).length - 1;
    return [",", ";", "\t"].reduce((best, s) => (count(s) > count(best) ? s : best), ",");   // as the server sniffs
  }

  async function readPreview() {
    const file = byId("upload-file").files[0];
    if (!file) { preview = null; renderPreview(); return; }
    const text = (await file.slice(0, PREVIEW_BYTES).text()).replace(/^\ufeff/, "");
    const lines = text.split(/\r?\n/);
    if (file.size > PREVIEW_BYTES) lines.pop();   // a partial last line
    const nonEmpty = lines.filter((l) => l.trim());
    preview = { file, lines: nonEmpty, truncated: file.size > PREVIEW_BYTES };
    renderPreview();
  }

  function parsedPreview() {
    if (!preview || !preview.lines.length) return null;
    const sep = chosenDelimiter(preview.lines[0]);
    const header = splitCsvLine(preview.lines[0], sep);
    const rows = preview.lines.slice(1, 1 + PREVIEW_ROWS).map((l) => splitCsvLine(l, sep));
    return { sep, header, rows, more: preview.lines.length - 1 - rows.length };
  }

  function guess(header, field) {
    const norm = header.map((x) => x.toLowerCase().replace(/[\s()[\]/]+/g, "_").replace(/_+$/, ""));
    const find = (re) => { const i = norm.findIndex((x) => re.test(x)); return i < 0 ? "" : header[i]; };
    if (field === "id") return find(/^(id|pose_?id|pose|point|name|step_order)$/);
    if (["weight", "cycle", "target"].includes(field)) return find(new RegExp(`^${field}$`));
    if (["x", "y", "z"].includes(field)) return find(new RegExp(`^(${field}|${field}_mm|${field}_m|pos_?${field}|meas(urement|ured)?_${field})$`));
    if (["rx", "ry", "rz"].includes(field)) return find(new RegExp(`^(${field}|${field}_deg|${field}_rad|meas(urement|ured)?_${field})$`));
    return "";
  }

  function guessJoints(header, n) {
    const numbered = [];
    header.forEach((name) => {
      const m = name.toLowerCase().match(/^(?:q|j|joint|joint_|axis|a)(\d+)(?:_?(?:deg|rad))?$/);
      if (m) numbered.push([Number(m[1]), name]);
    });
    numbered.sort((a, b) => a[0] - b[0]);
    if (numbered.length >= n) return numbered.slice(0, n).map((x) => x[1]);
    const named = header.filter((x) => /joint/i.test(x));
    return named.length >= n ? named.slice(0, n) : [];
  }

  function renderMapping(p) {
    const box = byId("upload-columns");
    const n = robot ? robot.n_joints : 6;
    const header = p ? p.header : [];
    const prev = {};
    box.querySelectorAll("select").forEach((s) => { prev[s.id] = s.value; });
    const joints = guessJoints(header, n);
    const sel = (id, label, value, required) => {
      const s = h("select", { id, dataset: { field: id.replace(/^map-/, "") } });
      RC.options(s, [["", required ? "— choose —" : "— none —"], ...header.map((c) => [c, c])],
        header.includes(prev[id]) ? prev[id] : value);
      s.addEventListener("change", renderPreview);
      return h("label", { class: "f" }, label, s);
    };
    fill(box,
      Array.from({ length: n }, (_, j) => sel(`map-q${j + 1}`, `q${j + 1} *`, joints[j] || "", true)),
      ["x", "y", "z"].map((f) => sel(`map-${f}`, `${f} *`, guess(header, f), true)),
      OPTIONAL_FIELDS.map((f) => sel(`map-${f}`, f, guess(header, f), false)),
      h("label", { class: "f" }, "Euler order of rx ry rz", h("input", { id: "map-euler", type: "text", size: "5", placeholder: "XYZ", title: "scipy Euler sequence: uppercase = intrinsic, lowercase = extrinsic" })));
  }

  function columnMap() {
    const n = robot ? robot.n_joints : 6;
    const val = (f) => byId(`map-${f}`).value;
    const map = { q: Array.from({ length: n }, (_, j) => val(`q${j + 1}`)), x: val("x"), y: val("y"), z: val("z") };
    const missing = [...map.q.map((v, j) => (v ? null : `q${j + 1}`)), ...["x", "y", "z"].filter((f) => !map[f])].filter(Boolean);
    if (missing.length) throw new Error(`column map: choose a column for ${missing.join(", ")}`);
    const rot = ["rx", "ry", "rz"].filter((f) => val(f));
    if (rot.length && rot.length !== 3) throw new Error(`column map: orientation needs all of rx, ry, rz or none, got ${rot.join(", ")}`);
    for (const f of OPTIONAL_FIELDS) if (val(f)) map[f] = val(f);
    const euler = byId("map-euler").value.trim();
    if (euler) map.euler = euler;
    return map;
  }

  function renderPreview() {
    const box = byId("upload-preview");
    const p = parsedPreview();
    const mapping = byId("upload-map-columns").checked;
    byId("upload-mapping").hidden = !mapping;
    if (mapping) renderMapping(p);
    if (!p) {
      fill(box, h("p", { class: "hint" }, "Choose a file to preview its first rows (parsed here, in the browser, with the delimiter and decimal mark above)."));
      return;
    }
    const used = new Map();
    if (mapping) byId("upload-columns").querySelectorAll("select").forEach((s) => { if (s.value) used.set(s.value, s.dataset.field); });
    const dec = byId("upload-decimal").value;
    const numeric = (s) => s !== "" && Number.isFinite(Number(dec === "," ? s.replace(/\./g, "").replace(",", ".") : s));
    const sepName = { ",": "comma", ";": "semicolon", "\t": "tab" }[p.sep];
    const head = h("tr", {}, p.header.map((c) => h("th", { class: used.has(c) ? "mapped" : null },
      c || h("span", { class: "muted" }, "(empty)"), used.has(c) ? h("div", { class: "small ok" }, `→ ${used.get(c)}`) : null)));
    const rows = p.rows.map((r) => h("tr", {}, p.header.map((c, i) => {
      const v = r[i] === undefined ? "" : r[i];
      const bad = used.has(c) && !["id"].includes(used.get(c)) && !numeric(v);
      return h("td", { class: bad ? "bad" : null, title: bad ? "not a number with this decimal mark" : null }, v);
    })));
    const widths = new Set(p.rows.map((r) => r.length));
    fill(box,
      h("p", { class: "hint" }, `Preview of ${preview.file.name} (${(preview.file.size / 1024).toFixed(1)} KiB): ${p.header.length} columns split on ${sepName}, first ${p.rows.length} data rows` +
        (p.more > 0 || preview.truncated ? " of more" : "") + ". The server parses the whole file and names the line and column of any problem."),
      widths.size > 1 || (p.rows[0] && p.rows[0].length !== p.header.length)
        ? h("p", { class: "state note" }, `Rows have ${[...widths].join("/")} fields but the header has ${p.header.length}: check the delimiter.`) : null,
      h("table", { class: "grid preview", id: "upload-preview-table" }, h("thead", {}, head), h("tbody", {}, rows)));
  }

  function setupUpload() {
    renderUploadState();
    const form = byId("upload-form");
    byId("upload-file").addEventListener("change", readPreview);
    for (const id of ["upload-delimiter", "upload-decimal", "upload-map-columns"]) byId(id).addEventListener("change", renderPreview);
    byId("upload-map-columns").addEventListener("change", () => {
      if (byId("upload-map-columns").checked) byId("upload-format").value = "default";
    });
    renderPreview();
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.clear("upload-result");
      RC.submitting(form, byId("upload-error"), async () => {
        const file = byId("upload-file").files[0];
        if (!file) throw new Error("file: choose a CSV file");
        const fd = new FormData();
        fd.append("file", file, file.name);
        fd.append("length_unit", byId("upload-length-unit").value);
        fd.append("angle_unit", byId("upload-angle-unit").value);
        if (byId("upload-joint-unit").value) fd.append("joint_unit", byId("upload-joint-unit").value);
        if (byId("upload-delimiter").value) fd.append("delimiter", byId("upload-delimiter").value);
        fd.append("decimal", byId("upload-decimal").value);
        if (byId("upload-map-columns").checked) {
          fd.append("columns", JSON.stringify(columnMap()));
          fd.append("format", "default");
        } else {
          fd.append("format", byId("upload-format").value);
        }
        const res = await api(`/api/campaigns/${campaignId}/measurements`, { method: "POST", form: fd });
        campaign = res.campaign;
        fill("upload-result", h("p", { class: "state success", id: "upload-success" },
          `Added ${res.added} pose(s) from ${file.name}; the campaign now holds ${campaign.n_poses}.`));
        renderHead();
        if (campaign.n_poses) { byId("run-submit").disabled = false; RC.clear("run-error"); }
        loadPage(0);
        renderScatter();
      });
    });
  }

  // --- load -----------------------------------------------------------------------------------
  async function load() {
    try {
      campaign = await api(`/api/campaigns/${campaignId}`);
    } catch (e) {
      RC.showError("campaign-head", e, `Campaign #${campaignId}`);
      for (const id of ["plot-points3d", "before-box", "points-box"]) RC.empty(id, "Not available: the campaign could not be read.");
      byId("run-form").hidden = true;
      byId("upload-form").hidden = true;
      return;
    }
    document.title = `${campaign.name} · robocal`;
    const [r, rs, cs, runList] = await Promise.allSettled([
      api(`/api/robots/${campaign.robot_id}`), api("/api/robots"), api("/api/campaigns"), api("/api/runs")]);
    robot = r.status === "fulfilled" ? r.value : null;
    robots = rs.status === "fulfilled" ? rs.value.items : (robot ? [robot] : []);
    campaigns = cs.status === "fulfilled" ? cs.value.items : [campaign];
    runs = runList.status === "fulfilled" ? runList.value.items : [];
    renderHead();
    if (r.status === "rejected") RC.showError("campaign-error", r.reason, `Robot #${campaign.robot_id}`);
    if (runList.status === "rejected") RC.showError("before-box", runList.reason, "GET /api/runs");
    else renderBefore();
    setupRunForm();
    setupUpload();
    byId("points-prev").addEventListener("click", () => loadPage(Math.max(0, offset - limit())));
    byId("points-next").addEventListener("click", () => loadPage(offset + limit()));
    byId("points-limit").addEventListener("change", () => loadPage(0));
    await Promise.all([loadPage(0), renderScatter()]);
  }

  load().finally(RC.ready);
})();
