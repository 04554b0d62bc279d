/* Campaign page, upload panel (window.CampaignUpload): the CSV upload form, its column map, and
   the preview of what the upload would store. Nothing is parsed here: the preview is the
   server's answer to the same form (POST /api/campaigns/{id}/measurements/preview) — the
   detected layout and what it means, the delimiter, the units, the first poses as they would be
   stored — or the refusal the upload would give. Also the point-table columns, shared with the
   campaign's point table (campaign.js). */
(function () {
  "use strict";
  const RC = window.RC;
  const { h, byId, fill, num } = RC;
  const OPTIONAL_FIELDS = ["rx", "ry", "rz", "id", "weight", "cycle", "target"];
  const DELIMITER_NAME = { ",": "comma", ";": "semicolon", "\t": "tab" };
  const DECIMAL_NAME = { ".": "point", ",": "comma" };
  const PREVIEW_INPUTS = ["upload-format", "upload-delimiter", "upload-decimal", "upload-length-unit",
    "upload-angle-unit", "upload-joint-unit", "upload-map-columns"];

  let ctx = null;     // {campaignId, robot, onUploaded(result)}
  let header = [];    // the chosen file's header fields, as the server split them
  let asked = 0;      // number of the latest preview request: older answers are dropped
  let timer = null;

  /** Columns of a table of stored poses (MeasurementRead): the point table and the preview. */
  function pointColumns(nJoints, robot, hasOrientation) {
    const joints = (robot && robot.robot_file.joints) || [];
    const cols = [
      { label: "seq", num: true, render: (m) => m.seq },
      { label: "pose id", render: (m) => h("code", {}, m.pose_id) },
    ];
    for (let j = 0; j < nJoints; j++) {
      const unit = (joints[j] || {}).type === "prismatic" ? "mm" : "°";
      cols.push({ label: `q${j + 1} (${unit})`, num: true, render: (m) => num(m.q_deg[j], 3) });
    }
    cols.push({ label: "x (mm)", num: true, render: (m) => num(m.x_mm, 3) },
      { label: "y (mm)", num: true, render: (m) => num(m.y_mm, 3) },
      { label: "z (mm)", num: true, render: (m) => num(m.z_mm, 3) });
    if (hasOrientation) {
      cols.push({ label: "rotation", render: (m) => (m.rotation ? h("span", { title: `R (row-major): ${m.rotation.map((v) => v.toFixed(6)).join(" ")}` }, "R ✓") : "—") });
    }
    cols.push({ label: "weight", num: true, render: (m) => (m.weight === null ? "—" : RC.sig(m.weight, 4)) },
      { label: "cycle", num: true, render: (m) => m.cycle }, { label: "target", num: true, render: (m) => m.target });
    return cols;
  }

  /** Show the form for an open campaign, or say why uploads are refused. */
  function renderState(campaign) {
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

  // --- column map ------------------------------------------------------------------------------
  /** A first choice for a column-map field among the header's names (the user can change it). */
  function guess(names, field) {
    const norm = names.map((x) => x.toLowerCase().replace(/[\s()[\]/]+/g, "_").replace(/_+$/, ""));
    const find = (re) => { const i = norm.findIndex((x) => re.test(x)); return i < 0 ? "" : names[i]; };
    if (field === "id") return find(/^(id|pose_?id|pose|point|name|step_order)$/);
    if (["weight", "cycle", "target"].includes(field)) return find(new RegExp(`^${field}$`));
    if (["x", "y", "z"].includes(field)) return find(new RegExp(`^(${field}|${field}_mm|${field}_m|pos_?${field}|meas(urement|ured)?_${field})$`));
    if (["rx", "ry", "rz"].includes(field)) return find(new RegExp(`^(${field}|${field}_deg|${field}_rad|meas(urement|ured)?_${field})$`));
    return "";
  }

  function guessJoints(names, n) {
    const numbered = [];
    names.forEach((name) => {
      const m = name.toLowerCase().match(/^(?:q|j|joint|joint_|axis|a)(\d+)(?:_?(?:deg|rad))?$/);
      if (m) numbered.push([Number(m[1]), name]);
    });
    numbered.sort((a, b) => a[0] - b[0]);
    if (numbered.length >= n) return numbered.slice(0, n).map((x) => x[1]);
    const named = names.filter((x) => /joint/i.test(x));
    return named.length >= n ? named.slice(0, n) : [];
  }

  function nJoints() { return ctx.robot ? ctx.robot.n_joints : 6; }

  function renderMapping() {
    const box = byId("upload-columns");
    const n = nJoints();
    const prev = {};
    box.querySelectorAll("select").forEach((s) => { prev[s.id] = s.value; });
    const euler = byId("map-euler") ? byId("map-euler").value : "";
    const joints = guessJoints(header, n);
    const sel = (id, label, value, required) => {
      const s = h("select", { id, dataset: { field: id.replace(/^map-/, "") } });
      RC.options(s, [["", required ? "— choose —" : "— none —"], ...header.map((c) => [c, c])],
        header.includes(prev[id]) ? prev[id] : value);
      s.addEventListener("change", schedulePreview);
      return h("label", { class: "f" }, label, s);
    };
    const eulerInput = h("input", { id: "map-euler", type: "text", size: "5", placeholder: "XYZ", value: euler,
      title: "scipy Euler sequence: uppercase = intrinsic, lowercase = extrinsic" });
    eulerInput.addEventListener("change", schedulePreview);
    fill(box,
      header.length ? null : h("p", { class: "hint" }, "The columns to choose from appear once the server has read the file's header."),
      Array.from({ length: n }, (_, j) => sel(`map-q${j + 1}`, `q${j + 1} *`, joints[j] || "", true)),
      ["x", "y", "z"].map((f) => sel(`map-${f}`, `${f} *`, guess(header, f), true)),
      OPTIONAL_FIELDS.map((f) => sel(`map-${f}`, f, guess(header, f), false)),
      h("label", { class: "f" }, "Euler order of rx ry rz", eulerInput));
  }

  /** The column map chosen by hand; throws naming what is missing. */
  function columnMap() {
    const val = (f) => (byId(`map-${f}`) ? byId(`map-${f}`).value : "");
    const map = { q: Array.from({ length: nJoints() }, (_, j) => val(`q${j + 1}`)), x: val("x"), y: val("y"), z: val("z") };
    const missing = [...map.q.map((v, j) => (v ? null : `q${j + 1}`)), ...["x", "y", "z"].filter((f) => !map[f])].filter(Boolean);
    if (missing.length) throw new Error(`column map: choose a column for ${missing.join(", ")}`);
    const rot = ["rx", "ry", "rz"].filter((f) => val(f));
    if (rot.length && rot.length !== 3) throw new Error(`column map: orientation needs all of rx, ry, rz or none, got ${rot.join(", ")}`);
    for (const f of OPTIONAL_FIELDS) if (val(f)) map[f] = val(f);
    const euler = byId("map-euler") ? byId("map-euler").value.trim() : "";
    if (euler) map.euler = euler;
    return map;
  }

  // --- the form as sent -----------------------------------------------------------------------
  /** The multipart body of the upload (and of its preview); `map`: a column map or null. */
  function formData(file, map) {
    const fd = new FormData();
    fd.append("file", file, file.name);
    fd.append("length_unit", byId("upload-length-unit").value);
    fd.append("angle_unit", byId("upload-angle-unit").value);
    if (byId("upload-joint-unit").value) fd.append("joint_unit", byId("upload-joint-unit").value);
    if (byId("upload-delimiter").value) fd.append("delimiter", byId("upload-delimiter").value);
    fd.append("decimal", byId("upload-decimal").value);
    if (byId("upload-map-columns").checked) {
      if (map) fd.append("columns", JSON.stringify(map));
      fd.append("format", "default");
    } else {
      fd.append("format", byId("upload-format").value);
    }
    return fd;
  }

  /** POST a form; a refusal throws RC.ApiError carrying the answer's `header` (when it has one). */
  async function postForm(path, fd) {
    const headers = { Accept: "application/json" };
    if (RC.token()) headers.Authorization = `Bearer ${RC.token()}`;
    let resp;
    try {
      resp = await fetch(RC.url(path), { method: "POST", headers, body: fd });
    } catch (e) {
      throw new RC.ApiError(0, `POST ${path}: the workbench did not answer (${e.message}); is the server running?`, "POST", path);
    }
    const body = await resp.json().catch(() => null);
    if (!resp.ok) {
      const detail = body && typeof body.detail === "string" ? body.detail : (resp.statusText || "no detail given");
      const err = new RC.ApiError(resp.status, detail, "POST", path);
      err.header = body && Array.isArray(body.header) ? body.header : null;
      throw err;
    }
    return body;
  }

  // --- preview --------------------------------------------------------------------------------
  function schedulePreview() {
    clearTimeout(timer);
    timer = setTimeout(refreshPreview, 120);
  }

  /** Keep the header the server read; a new one gets new column-map choices (and a new preview). */
  function setHeader(names) {
    const changed = names.join("\u0000") !== header.join("\u0000");
    header = names;
    if (changed && byId("upload-map-columns").checked) {
      renderMapping();
      schedulePreview();
    }
  }

  async function refreshPreview() {
    const file = byId("upload-file").files[0];
    const box = byId("upload-preview");
    const mapping = byId("upload-map-columns").checked;
    byId("upload-mapping").hidden = !mapping;
    if (!file) {
      asked++;
      setHeader([]);
      fill(box, h("p", { class: "hint" }, "Choose a file: the server reads it as the upload would and shows what it would store (nothing is stored until you upload)."));
      return;
    }
    let map = null;
    let mapError = null;
    if (mapping) { try { map = columnMap(); } catch (e) { mapError = e; } }
    const ask = ++asked;
    fill(box, h("p", { class: "state loading" }, `Reading ${file.name} on the server…`));
    let answer = null;
    let error = null;
    try {
      answer = await postForm(`/api/campaigns/${ctx.campaignId}/measurements/preview`, formData(file, map));
    } catch (e) {
      error = e;
    }
    if (ask !== asked) return;   // a newer preview is on its way
    setHeader(answer ? answer.header : (error && error.header) || []);
    renderPreview(file, answer, mapError ? null : error, mapError);
  }

  function unitsText(units) {
    return Object.entries(units || {}).map(([k, v]) => `${k} ${v}`).join(", ");
  }

  function renderPreview(file, answer, error, mapError) {
    const headerLine = header.length
      ? h("p", { class: "hint", id: "upload-preview-header" }, h("b", {}, "File header: "), h("code", {}, header.join(", ")))
      : null;
    if (mapError) {
      fill("upload-preview", h("p", { class: "state note", id: "upload-preview-error" }, mapError.message), headerLine);
      return;
    }
    if (error) {
      fill("upload-preview", h("div", { id: "upload-preview-error" }, RC.errorBox(error, `Preview of ${file.name}`)),
        h("p", { class: "hint" }, "This is what the upload would answer: nothing was stored."), headerLine);
      return;
    }
    const a = answer;
    const more = a.n_poses > a.rows.length ? ` (first ${a.rows.length} shown)` : "";
    fill("upload-preview",
      h("p", { id: "upload-preview-layout" }, h("b", {}, "Layout: "), a.layout_description),
      h("p", { class: "hint", id: "upload-preview-summary" },
        `${file.name}: ${a.n_poses} pose(s)${more}; split on ${DELIMITER_NAME[a.delimiter] || JSON.stringify(a.delimiter)}, ` +
        `decimal ${DECIMAL_NAME[a.decimal] || a.decimal}; units ${unitsText(a.units)}; ` +
        (a.ids_generated ? "no pose ids in the file: they are numbered by seq" : "pose ids from the file") +
        ". The rows as the point table would list them (joints in deg, positions in mm):"),
      RC.table(pointColumns(a.rows.length ? a.rows[0].q_deg.length : nJoints(), ctx.robot, a.has_orientation), a.rows,
        { id: "upload-preview-table", cls: "preview" }),
      headerLine);
  }

  // --- upload ---------------------------------------------------------------------------------
  /** Wire the form: `options` {campaignId, robot, onUploaded(result)}. */
  function setup(options) {
    ctx = options;
    const form = byId("upload-form");
    byId("upload-file").addEventListener("change", schedulePreview);
    for (const id of PREVIEW_INPUTS) byId(id).addEventListener("change", schedulePreview);
    byId("upload-map-columns").addEventListener("change", () => {
      if (byId("upload-map-columns").checked) { byId("upload-format").value = "default"; renderMapping(); }
    });
    refreshPreview();
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.clear("upload-result");
      RC.submitting(form, byId("upload-error"), async () => {
        const file = byId("upload-file").files[0];
        if (!file) throw new Error("file: choose a CSV file");
        const map = byId("upload-map-columns").checked ? columnMap() : null;
        const res = await RC.api(`/api/campaigns/${ctx.campaignId}/measurements`, { method: "POST", form: formData(file, map) });
        fill("upload-result", h("p", { class: "state success", id: "upload-success" },
          `Added ${res.added} pose(s) from ${file.name}; the campaign now holds ${res.campaign.n_poses}.`, " ",
          h("span", { id: "upload-layout" }, `Read as: ${res.layout_description}.`)));
        byId("upload-file").value = "";   // uploaded: a second upload of it would repeat its pose ids
        refreshPreview();
        ctx.onUploaded(res);
      });
    });
  }

  window.CampaignUpload = { setup, renderState, pointColumns };
})();
