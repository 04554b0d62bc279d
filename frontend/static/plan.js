/* Plan page: a form for a measurement plan of one robot version (poses, criterion, instrument,
   noise, joint range prefilled with the robot's limits, optional workspace and keep-out boxes,
   planning TCP) → POST /api/robots/{id}/plans → the job followed as the run page follows its
   own → the plan: observability indices, downloads (CSV and the programs the robot takes),
   expected σ per parameter, σ against the number of poses, the planned poses. The robot's
   earlier plans are listed; `?plan=<id>` shows one of them. Numbers in mm / deg as the API sends them. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, badge, sig } = RC;
  const robotId = Number(byId("page").dataset.robotId);
  const AXES = ["x", "y", "z"];
  const FRAME = ["x", "y", "z", "rx", "ry", "rz"];
  const UNIT_LABEL = { mm: "lengths (mm)", deg: "angles (deg)" };
  const UNIT_COLOR = { mm: "#1f5fbf", deg: "#e07b00" };
  let robot = null;
  let keepOutCount = 0;

  // --- form --------------------------------------------------------------------------------
  function numberInput(id, value, attrs) {
    return h("input", Object.assign({ id, type: "number", step: "any", value: value === undefined || value === null ? null : String(value), size: "8" }, attrs || {}));
  }

  function jointInputs() {
    const units = robot.robot_file.joints.map((j) => ((j.type || "revolute") === "prismatic" ? "mm" : "deg"));
    fill("plan-joints", robot.joint_limits_deg.map(([lo, hi], i) => h("label", { class: "f" }, `joint ${i + 1} (${units[i]})`,
      h("span", { class: "pm" }, numberInput(`plan-joint-${i}-lo`, lo, { required: true, title: `lower limit ${lo}` }), " … ",
        numberInput(`plan-joint-${i}-hi`, hi, { required: true, title: `upper limit ${hi}` })))));
  }

  function boxInputs(prefix) {
    return [["lo", "min"], ["hi", "max"]].map(([k, word]) => h("div", { class: "row" },
      AXES.map((a) => h("label", { class: "f" }, `${a} ${word} (mm)`, numberInput(`${prefix}-${k}-${a}`, null, { required: true })))));
  }

  function addKeepOut() {
    const i = keepOutCount++;
    const row = h("div", { class: "row keep-out", id: `plan-keep-out-${i}`, dataset: { index: String(i) } },
      h("div", {}, boxInputs(`plan-keep-out-${i}`)),
      h("button", { type: "button", id: `plan-keep-out-${i}-remove`, onclick: () => row.remove() }, "Remove"));
    byId("plan-keep-out").appendChild(row);
  }

  function toolInputs() {
    const tool = robot.robot_file.tool || {};
    fill("plan-tool", FRAME.map((k) => h("label", { class: "f" }, `${k} (${k.startsWith("r") ? "deg" : "mm"})`,
      numberInput(`plan-tool-${k}`, tool[k] || 0, { disabled: true }))));
  }

  function value(id) {
    const el = byId(id);
    const v = el.valueAsNumber;
    if (!Number.isFinite(v)) throw new Error(`${el.closest("label") ? el.closest("label").textContent.trim() : id}: expected a number`);
    return v;
  }

  function box(prefix) {
    return { lo: AXES.map((a) => value(`${prefix}-lo-${a}`)), hi: AXES.map((a) => value(`${prefix}-hi-${a}`)) };
  }

  function requestBody() {
    const body = {
      n_poses: value("plan-n-poses"),
      criterion: byId("plan-criterion").value,
      orientation: byId("plan-orientation").value === "6d",
      noise_mm: value("plan-noise-mm"),
      n_candidates: value("plan-candidates"),
      seed: value("plan-seed"),
      method: byId("plan-method").value,
      joint_range_deg: robot.joint_limits_deg.map((_, i) => [value(`plan-joint-${i}-lo`), value(`plan-joint-${i}-hi`)]),
      keep_out: [...document.querySelectorAll("#plan-keep-out .keep-out")].map((row) => box(`plan-keep-out-${row.dataset.index}`)),
    };
    if (byId("plan-noise-deg").value !== "") body.noise_deg = value("plan-noise-deg");
    const names = byId("plan-parameters").value.split(",").map((s) => s.trim()).filter(Boolean);
    if (names.length && !(names.length === 1 && names[0] === "full")) body.parameters = names;
    if (byId("plan-workspace-on").checked) body.workspace = box("plan-workspace");
    if (byId("plan-tool-on").checked) body.tool = Object.fromEntries(FRAME.map((k) => [k, value(`plan-tool-${k}`)]));
    return body;
  }

  async function submit() {
    const body = requestBody();
    const created = await api(`/api/robots/${robotId}/plans`, { method: "POST", json: body });
    history.replaceState(null, "", `?plan=${created.plan.id}`);
    await follow(created.plan);
  }

  // --- job and result ------------------------------------------------------------------------
  async function follow(plan) {
    byId("plan-result").hidden = true;
    if (plan.result) { renderResult(plan); return; }
    if (!plan.job_id) { RC.empty("plan-list-box", `Plan #${plan.id} has no job recorded.`); return; }
    byId("plan-job-panel").hidden = false;
    const box = RC.jobBox("plan-job");
    fill("plan-job-box", box);
    try {
      await RC.followJob(plan.job_id, box.update, 500);
      const done = await api(`/api/plans/${plan.id}`);
      await loadList();
      if (done.result) renderResult(done);
    } catch (e) {
      RC.showError("plan-job-box", e, `Job #${plan.job_id}`);
    }
  }

  function card(key, value, title) {
    return h("div", { class: "card", title: title || null }, h("div", { class: "k" }, key), h("div", { class: "v" }, value));
  }

  function renderResult(plan) {
    const r = plan.result;
    const req = plan.request;
    byId("plan-result").hidden = false;
    fill("plan-result-title", `Plan #${plan.id} `, h("span", { class: "aside" },
      `${r.q_deg.length} poses · ${r.criterion}-optimal · ${req.orientation ? "6D" : "position only"} · noise σ ${r.noise.mm} mm` +
      `${r.noise.deg ? ` / ${r.noise.deg} deg` : ""} · ${r.n_candidates} candidates · ${r.exchanges} exchanges`));
    fill("plan-indices", Object.entries(r.indices).map(([k, v]) => card(k, sig(v, 4), "observability index of the scaled identification Jacobian")),
      card("identifiable", String(r.names.length), "parameters the plan makes identifiable"));
    fill("plan-downloads", h("b", {}, "Download"), r.programs.map((name) => h("a", {
      id: `plan-download-${name}`, class: "button", href: RC.url(`/api/plans/${plan.id}/files/${name}`), download: "",
      title: name === "csv" ? "pose id and joints (deg / mm)" : `a ${name} program moving through the poses in order`,
    }, name === "csv" ? "poses (CSV)" : `${name} program`)));
    fill("plan-redundant", r.redundant.length ? h("p", { class: "state note" },
      `Not identifiable by any pose set (redundant, left out): ${r.redundant.join(", ")}`) : null);
    fill("plan-sigma-box", RC.table([
      { label: "parameter", render: (n) => h("code", {}, n) },
      { label: "σ", num: true, render: (n) => sig(r.sigma[n], 3) },
      { label: "unit", render: (n) => r.units[n] },
    ], r.names.filter((n) => n in r.sigma), { id: "plan-sigma-table", empty: "No identifiable parameter." }));
    const jointUnits = robot.robot_file.joints.map((j) => ((j.type || "revolute") === "prismatic" ? "mm" : "deg"));
    fill("plan-poses-box", RC.table([
      { label: "pose", render: (row) => r.pose_ids[row] },
      ...jointUnits.map((u, j) => ({ label: `q${j + 1} (${u})`, num: true, render: (row) => RC.num(r.q_deg[row][j], 3) })),
    ], r.q_deg.map((_, i) => i), { id: "plan-poses-table" }));
    plotCurve(plan);
    RC.ready();
  }

  function median(values) {
    const v = values.filter(RC.finite).sort((a, b) => a - b);
    return v.length ? RC.quantile(v, 0.5) : null;
  }

  function plotCurve(plan) {
    const r = plan.result;
    const curve = r.sigma_curve;
    const names = Object.keys(curve.sigma);
    const traces = [];
    const all = [];
    for (const unit of ["mm", "deg"]) {
      const group = names.filter((n) => r.units[n] === unit);
      if (!group.length) continue;
      const at = (k) => group.map((n) => curve.sigma[n][k]);
      const max = curve.n.map((_, k) => { const v = at(k).filter(RC.finite); return v.length ? Math.max(...v) : null; });
      const med = curve.n.map((_, k) => median(at(k)));
      all.push(...max, ...med);
      const color = UNIT_COLOR[unit];
      traces.push({ x: curve.n, y: max, name: `max σ, ${UNIT_LABEL[unit]}`, mode: "lines+markers", line: { color, width: 2.5 } });
      traces.push({ x: curve.n, y: med, name: `median σ, ${UNIT_LABEL[unit]}`, mode: "lines+markers", line: { color, width: 2, dash: "dash" } });
      for (const n of group) {
        traces.push({ x: curve.n, y: curve.sigma[n], name: `${n} (${unit})`, mode: "lines", visible: "legendonly",
          line: { color: RC.alpha(color, 0.55), width: 1 } });
      }
    }
    const y = all.filter((v) => RC.finite(v) && v > 0);
    fill("plan-curve-csv", RC.csvButton("plan-curve-download", `plan-${plan.id}-sigma-curve.csv`,
      () => ({ header: ["n_poses", ...names.map((n) => `${n} (${r.units[n]})`)], rows: curve.n.map((n, k) => [n, ...names.map((m) => curve.sigma[m][k])]) })));
    RC.plot("plot-plan-sigma", traces, {
      xaxis: RC.axis("number of poses (the first n of the plan)", { type: "log", tickmode: "array", tickvals: curve.n, ticktext: curve.n.map(String) }),
      yaxis: y.length ? RC.logAxis("expected σ (mm / deg)", y) : RC.axis("expected σ (mm / deg)", { type: "log" }),
      legend: { orientation: "v", x: 1.02, y: 1, font: { size: 11 } },
      margin: { l: 62, r: 10, t: 20, b: 50 },
    });
  }

  // --- earlier plans -------------------------------------------------------------------------
  async function loadList() {
    let list;
    try {
      list = await api(`/api/robots/${robotId}/plans`);
    } catch (e) {
      RC.showError("plan-list-box", e, "Plans");
      return [];
    }
    fill("plan-list-box", RC.table([
      { label: "plan", render: (p) => h("a", { href: `?plan=${p.id}`, class: "plan-open", dataset: { planId: String(p.id) } }, `#${p.id}`) },
      { label: "status", render: (p) => badge(p.status) },
      { label: "poses", num: true, render: (p) => String(p.request.n_poses) },
      { label: "criterion", render: (p) => p.request.criterion || "D" },
      { label: "instrument", render: (p) => (p.request.orientation ? "6D" : "position") },
      { label: "O1", num: true, render: (p) => (p.result ? sig(p.result.indices.O1, 3) : null) },
      { label: "created", render: (p) => RC.date(p.created_at) },
    ], list.items.slice().reverse(), { id: "plan-list-table", empty: "No plan of this robot version yet." }));
    return list.items;
  }

  async function init() {
    try {
      robot = await api(`/api/robots/${robotId}`);
    } catch (e) {
      RC.showError("plan-head", e, `Robot #${robotId}`);
      RC.ready();
      return;
    }
    fill("plan-head", h("h1", {}, "Plan measurement poses ", h("span", { class: "sub" }, `${robot.name} v${robot.version}`)),
      h("div", { class: "meta" }, h("span", {}, h("b", {}, "robot"), link(`/robots/${robot.id}`, `#${robot.id} ${robot.name} v${robot.version}`)),
        h("span", {}, h("b", {}, "joints"), String(robot.n_joints)), h("span", {}, h("b", {}, "controller"), h("code", {}, robot.controller))));
    jointInputs();
    fill("plan-workspace", boxInputs("plan-workspace"));
    byId("plan-workspace").querySelectorAll("input").forEach((el) => { el.disabled = true; });
    byId("plan-workspace-on").addEventListener("change", (ev) => {
      byId("plan-workspace").querySelectorAll("input").forEach((el) => { el.disabled = !ev.target.checked; });
    });
    toolInputs();
    byId("plan-tool-on").addEventListener("change", (ev) => {
      byId("plan-tool").querySelectorAll("input").forEach((el) => { el.disabled = !ev.target.checked; });
    });
    byId("plan-keep-out-add").addEventListener("click", addKeepOut);
    const form = byId("plan-form");
    form.addEventListener("submit", (ev) => { ev.preventDefault(); RC.submitting(form, "plan-error", submit); });
    byId("plan-submit").disabled = false;
    const items = await loadList();
    const wanted = Number(new URLSearchParams(location.search).get("plan"));
    const shown = items.find((p) => p.id === wanted);
    if (shown) await follow(shown);
    else RC.ready();
  }

  init();
})();
