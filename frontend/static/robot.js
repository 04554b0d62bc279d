/* Robot page: convention, parameter table (nominal + per-run identified values, Δ ± σ),
   the controller section — the robot's profile (title, name, note), a profile selector
   (GET /api/controllers), the compensable set as a checklist of `controller_parameters`
   (the controller's name, robocal's name, the controller's unit) and the scheme labels it
   gives, "Save" → PUT /api/robots/{id} (200: edited in place; 201: the robot was locked, the
   answer is a new version, opened) —, frames, joint limits, the robot's campaigns and runs. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, num, badge, finite } = RC;
  const robotId = Number(byId("page").dataset.robotId);
  const MAX_RUNS = 6;

  function nominalDecimals(unit) { return unit === "deg" ? 4 : 3; }

  function head(robot, versions) {
    const file = robot.robot_file;
    fill("robot-head",
      h("h1", {}, `${robot.name} `, h("span", { class: "sub" }, `v${robot.version} · ${robot.convention.toUpperCase()} · ${robot.n_joints} joints`), " ",
        robot.locked ? h("span", { class: "badge", title: "a run used this version: an edit creates a new version" }, "locked") : h("span", { class: "badge st-open" }, "editable"), " ",
        robot.urdf ? h("span", { class: "badge st-urdf", id: "robot-urdf", title: "imported from a URDF: its joints' origins are the parameters" }, "URDF") : null),
      h("div", { class: "meta" },
        h("span", {}, h("b", {}, "id"), `#${robot.id}`),
        h("span", {}, h("b", {}, "lineage"), `#${robot.lineage_id}`),
        h("span", {}, h("b", {}, "versions"), versions.map((v, i) => [i ? ", " : "", v.id === robot.id ? `v${v.version}` : link(`/robots/${v.id}`, `v${v.version}`)])),
        h("span", {}, h("b", {}, "source"), h("code", {}, robot.source)),
        robot.controller ? h("span", { id: "robot-controller" }, h("b", {}, "controller"), h("code", { title: robot.controller_title || null }, robot.controller)) : null,
        h("span", {}, h("b", {}, "created"), RC.date(robot.created_at, true)),
        file.meta && file.meta.source ? h("span", {}, h("b", {}, "reference"), file.meta.source) : null,
        h("button", { type: "button", id: "robot-file-download", class: "csv", onclick: () => RC.download(`robot-${robot.id}-${robot.name}.json`, `${JSON.stringify(file, null, 2)}\n`, "application/json") }, "Download robot file (JSON, mm/deg)")),
      (robot.warnings || []).length ? h("div", { id: "robot-warnings" }, robot.warnings.map((w) => h("p", { class: "state note" }, `Import warning: ${w}`))) : null);
  }

  /** Per-run columns: identified value and Δ ± σ at the resolution of σ. */
  function paramTable(robot, runs) {
    const comp = new Set(robot.compensable);
    const byRun = runs.map((r) => new Map(r.summary.parameters.map((p) => [p.name, p])));   // mm / deg, as the API sends them
    const top = h("tr", {}, h("th", { colspan: "4" }, ""), runs.map((r) =>
      h("th", { colspan: "2", class: "runhead", title: RC.runTitle(r) }, link(`/runs/${r.id}`, RC.runLabel(r)), h("span", { class: "muted" }, ` · campaign #${r.campaign_id}`))));
    const sub = h("tr", {}, h("th", {}, "parameter"), h("th", {}, "unit"), h("th", { class: "num" }, "nominal"),
      h("th", { title: "in the controller-compensable set" }, "comp."),
      runs.map(() => [h("th", { class: "num" }, "identified"), h("th", { class: "num", title: "identified − nominal ± 1σ" }, "Δ ± σ")]));
    const rows = robot.parameters.map((p) => h("tr", {},
      h("td", {}, h("code", {}, p.name)), h("td", {}, p.unit), h("td", { class: "num" }, num(p.value, nominalDecimals(p.unit))),
      h("td", {}, comp.has(p.name) ? h("span", { class: "tag comp" }, "✓") : ""),
      byRun.map((m) => {
        const q = m.get(p.name);
        if (!q) return [h("td", { class: "num muted" }, "—"), h("td", { class: "num muted", title: "this scheme keeps the nominal value" }, "nominal")];
        if (q.status !== "fitted") return [h("td", { class: "num muted" }, num(q.identified, nominalDecimals(q.unit))), h("td", { class: "num muted", title: "kept at its value (not identified)" }, q.status)];
        const d = RC.decimalsFor(q.sigma);
        const strong = finite(q.sigma) && q.sigma > 0 && Math.abs(q.delta) > 3 * q.sigma;
        return [h("td", { class: "num" }, num(q.identified, d)),
          h("td", { class: `num${strong ? "" : " muted"}`, title: strong ? "|Δ| > 3σ" : "|Δ| ≤ 3σ: not distinguishable from nominal" },
            `${q.delta >= 0 ? "+" : ""}${num(q.delta, d)}`, h("span", { class: "pm" }, ` ± ${RC.sig(q.sigma, 2)}`))];
      })));
    return h("table", { id: "params-table", class: runs.length ? "grid" : "grid narrow" }, h("thead", {}, runs.length ? top : null, sub), h("tbody", {}, rows));
  }

  function paramCsv(robot, runs) {
    return () => {
      const header = ["parameter", "unit", "nominal", "compensable"];
      runs.forEach((r) => header.push(`run${r.id}_identified`, `run${r.id}_delta`, `run${r.id}_sigma`, `run${r.id}_status`));
      const maps = runs.map((r) => new Map(r.summary.parameters.map((p) => [p.name, p])));
      const comp = new Set(robot.compensable);
      const rows = robot.parameters.map((p) => {
        const row = [p.name, p.unit, p.value, comp.has(p.name) ? 1 : 0];
        maps.forEach((m) => { const q = m.get(p.name); row.push(q ? q.identified : null, q ? q.delta : null, q ? q.sigma : null, q ? q.status : ""); });
        return row;
      });
      return { header, rows };
    };
  }

  function renderParams(robot, runs) {
    const done = runs.filter((r) => r.status === "succeeded" && r.summary && r.summary.parameters).reverse();
    const shown = done.slice(0, MAX_RUNS).reverse();
    const note = byId("params-runs-note");
    if (!done.length) {
      fill(note, h("p", { class: "state empty" }, runs.length
        ? `No succeeded run of this robot version yet (${runs.length} run(s): ${runs.map((r) => `#${r.id} ${r.status}`).join(", ")}); identified values appear here once one succeeds.`
        : "No run of this robot version yet: identified values and Δ ± σ appear here once a run succeeds (start one from a campaign page)."));
    } else {
      fill(note, h("div", { class: "links" },
        h("span", { class: "hint" }, `Runs shown: ${shown.map(RC.runLabel).join(", ")}${done.length > shown.length ? ` (latest ${MAX_RUNS} of ${done.length})` : ""}. Δ in grey: |Δ| ≤ 3σ.`),
        RC.csvButton("params-csv", `robot-${robot.id}-parameters.csv`, paramCsv(robot, shown), "Download table CSV")));
    }
    fill("params-table-box", paramTable(robot, shown));
  }

  function frameTable(robot) {
    const f = robot.robot_file;
    const units = f.units || { length: "mm", angle: "deg" };
    return h("table", { class: "grid", id: "frames-table" },
      h("thead", {}, h("tr", {}, h("th", {}, ""), h("th", { class: "num" }, "base (world → base)"), h("th", { class: "num" }, "tool (flange → TCP)"))),
      h("tbody", {}, ["x", "y", "z", "rx", "ry", "rz"].map((k) => {
        const ang = k.startsWith("r");
        return h("tr", {}, h("td", {}, `${k} (${ang ? units.angle : units.length})`),
          h("td", { class: "num" }, num((f.base || {})[k], ang ? 4 : 3)), h("td", { class: "num" }, num((f.tool || {})[k], ang ? 4 : 3)));
      })));
  }

  function renderSide(robot, campaigns, runs) {
    byId("frames-box").replaceChildren(frameTable(robot));
    const joints = robot.robot_file.joints || [];
    fill("limits-box", RC.table([
      { label: "joint", render: (_, i) => `J${i + 1}` },
      { label: "type", render: (_, i) => (joints[i] || {}).type || "revolute" },
      { label: "lower", num: true, render: (l, i) => `${num(l[0], 1)} ${(joints[i] || {}).type === "prismatic" ? "mm" : "°"}` },
      { label: "upper", num: true, render: (l, i) => `${num(l[1], 1)} ${(joints[i] || {}).type === "prismatic" ? "mm" : "°"}` },
      { label: "range", num: true, render: (l, i) => `${num(l[1] - l[0], 1)} ${(joints[i] || {}).type === "prismatic" ? "mm" : "°"}` },
    ], robot.joint_limits_deg, { id: "limits-table" }));
    fill("robot-campaigns-box",
      h("h3", {}, "Campaigns"),
      RC.table([
        { label: "campaign", cls: "wrap", render: (c) => link(`/campaigns/${c.id}`, `#${c.id} ${c.name}`) },
        { label: "status", render: (c) => badge(c.status) },
        { label: "poses", num: true, render: (c) => c.n_poses },
      ], campaigns, { empty: "No campaign of this robot version yet: create one on the home page." }),
      h("h3", {}, "Runs"),
      RC.table([
        { label: "run", render: (r) => link(`/runs/${r.id}`, RC.runLabel(r)) },
        { label: "status", render: (r) => badge(r.status) },
        { label: "after RMS (mm)", num: true, render: (r) => (r.summary && r.summary.validation ? num(r.summary.validation.after.rms, 3) : "—") },
      ], runs.slice().reverse(), { empty: "No run yet." }));
  }

  let profiles = null;   // GET /api/controllers, read once per page

  function readProfiles() {
    if (!profiles) profiles = api("/api/controllers").then((d) => d.items);
    return profiles;
  }

  function afterColon(title) { const i = title.indexOf(": "); return i < 0 ? title : title.slice(i + 2); }

  // --- controller: profile, note, compensable set (PUT /api/robots/{id}) ----------------------
  function schemeList(robot) {
    const own = (robot.schemes || []).filter((s) => s.needs_compensable);
    if (!own.length) return null;
    return h("ul", { class: "plain", id: "controller-schemes" }, own.map((s) =>
      h("li", { dataset: { scheme: s.name } }, h("span", { class: "tag comp", title: s.title }, s.label), " ", h("span", { class: "hint" }, afterColon(s.title)))));
  }

  function setHint(robot) {
    const n = robot.compensable.length;
    const t10 = RC.schemeLabel("t10", robot.id);
    if (!n) return `This robot declares no controller-compensable parameters: ${RC.schemeLabel("d10", robot.id)} and ${t10} are not available.`;
    return `${n} of ${robot.parameters.length} parameters compensable; the other ${robot.parameters.length - n} can only be absorbed by ${t10} or handled by target correction.`;
  }

  function checklist(robot) {
    const chosen = new Set(robot.compensable);
    const rows = robot.controller_parameters || [];
    return RC.table([
      { label: "", title: "in the compensable set", render: (p) => h("input", { type: "checkbox", name: "compensable", value: p.robocal, checked: chosen.has(p.robocal), dataset: { param: p.robocal }, "aria-label": `${p.controller} (${p.robocal})` }) },
      { label: "controller", title: "the controller's name", render: (p) => h("code", {}, p.controller) },
      { label: "robocal", title: "robocal's parameter", render: (p) => (p.robocal === p.controller ? h("span", { class: "muted", title: "the controller uses robocal's name" }, "same") : h("code", { class: "muted" }, p.robocal)) },
      { label: "unit", title: "the controller's unit", render: (p) => p.unit },
    ], rows, { id: "compensable-table", empty: `Controller profile ${robot.controller} has no parameters for this ${robot.convention.toUpperCase()} arm.` });
  }

  function checked() {
    return Array.from(document.querySelectorAll("#compensable-table input[name=compensable]:checked")).map((c) => c.value);
  }

  /** Render the section into #controller-box / #compensable-box and wire #controller-form;
      onSaved(saved, created) gets the PUT's answer (created: a new version). */
  async function renderController(robot, onSaved) {
    const box = byId("controller-box");
    const form = byId("controller-form");
    const select = h("select", { id: "controller-profile" });
    const pending = h("p", { class: "state note", id: "controller-pending", hidden: true });
    fill(box,
      h("h3", { id: "controller-title" }, robot.controller_title || robot.controller || "controller", " ", h("code", { id: "controller-name" }, robot.controller || "—")),
      robot.controller_note ? h("p", { class: "note-text", id: "controller-note" }, robot.controller_note) : null,
      h("div", { class: "row" }, h("label", { class: "f" }, "controller profile", select)),
      pending,
      h("h3", {}, "Schemes on this robot ", h("span", { class: "aside" }, "their labels count the compensable set")),
      schemeList(robot) || h("p", { class: "state empty" }, "No compensable parameter: the direct and re-identified schemes are not available."));
    const count = h("span", { class: "hint", id: "compensable-count" });
    const table = checklist(robot);
    const all = (on) => () => { table.querySelectorAll("input[name=compensable]").forEach((c) => { c.checked = on; }); update(); };
    fill("compensable-box",
      h("div", { class: "links" }, h("button", { type: "button", id: "compensable-all", onclick: all(true) }, "all"),
        h("button", { type: "button", id: "compensable-none", onclick: all(false) }, "none"), count),
      h("div", { class: "scroll tall" }, table),
      h("p", { class: "hint", id: "compensable-hint" }, setHint(robot)));
    const save = byId("controller-save");
    const before = [...robot.compensable].sort().join("\n");
    function update() {
      const switching = select.value && select.value !== robot.controller;
      table.querySelectorAll("input[name=compensable]").forEach((c) => { c.disabled = switching; });
      const n = checked().length;
      count.textContent = `${n} of ${(robot.controller_parameters || []).length} checked (saved: ${robot.compensable.length})`;
      pending.hidden = !switching;
      if (switching) fill(pending, `Save switches this robot to controller profile ${select.value}: the checklist then lists the parameters it can hold.`);
      save.disabled = !switching && checked().sort().join("\n") === before;
    }
    table.addEventListener("change", update);
    select.addEventListener("change", update);
    form.onsubmit = (ev) => {
      ev.preventDefault();
      RC.submitting(form, byId("controller-error"), async () => {
        const body = select.value && select.value !== robot.controller ? { controller: select.value } : { compensable: checked() };
        const saved = await api(`/api/robots/${robot.id}`, { method: "PUT", json: body });
        await onSaved(saved, saved.id !== robot.id);
      });
    };
    update();
    try {
      const items = await readProfiles();
      RC.options(select, items.map((p) => [p.name, `${p.name} — ${p.title}`]), robot.controller);
      for (const opt of select.options) opt.title = (items.find((p) => p.name === opt.value) || {}).note || "";
    } catch (e) {
      RC.options(select, [[robot.controller || "", robot.controller || "(unknown)"]], robot.controller);
      RC.showError("controller-error", e, "GET /api/controllers");
    }
    update();
  }

  /** After a save: a new version (the robot was locked) opens on its page, else this page redraws. */
  async function saved(robot, created) {
    if (created) {
      window.location.href = RC.url(`/robots/${robot.id}?created_from=${robotId}`);
      return;
    }
    await load();
    fill("controller-result", h("p", { class: "state success", id: "controller-saved" },
      `Saved: controller ${robot.controller}, ${robot.compensable.length} compensable parameter(s); schemes ${(robot.schemes || []).filter((s) => s.needs_compensable).map((s) => s.label).join(", ") || "—"}.`));
  }

  /** This page opened after a save created it as a new version of a locked robot. */
  function createdNote(robot) {
    const from = new URLSearchParams(window.location.search).get("created_from");
    if (!from) return;
    fill("controller-result", h("p", { class: "state success", id: "controller-new-version" },
      `New version created: robot #${from} is locked (a run used it), so the change was saved as v${robot.version} (#${robot.id}).`));
  }

  async function load() {
    let robot;
    try {
      robot = RC.useRobots([await api(`/api/robots/${robotId}`)])[0];
    } catch (e) {
      RC.showError("robot-head", e, `Robot #${robotId}`);
      for (const id of ["params-table-box", "controller-box", "compensable-box", "limits-box", "robot-campaigns-box"]) RC.empty(id, "Not available: the robot could not be read.");
      byId("controller-form").hidden = true;
      byId("import-details").open = true;
      return;
    }
    document.title = `${robot.name} v${robot.version} · robocal`;
    const [all, runs, campaigns] = await Promise.allSettled([api("/api/robots"), api(`/api/runs?robot_id=${robotId}&include_parameters=true`), api(`/api/campaigns?robot_id=${robotId}`), RC.schemesReady]);
    const versions = all.status === "fulfilled" ? all.value.items.filter((r) => r.lineage_id === robot.lineage_id) : [robot];
    head(robot, versions);
    const runItems = runs.status === "fulfilled" ? runs.value.items : [];
    if (runs.status === "rejected") RC.showError("params-runs-note", runs.reason, "GET /api/runs");
    else renderParams(robot, runItems);
    if (runs.status === "rejected") fill("params-table-box", paramTable(robot, []));
    renderSide(robot, campaigns.status === "fulfilled" ? campaigns.value.items : [], runItems);
    if (campaigns.status === "rejected") RC.showError("robot-campaigns-box", campaigns.reason, "GET /api/campaigns");
    await renderController(robot, saved);
    return robot;
  }

  load().then((robot) => { if (robot) createdNote(robot); }).finally(RC.ready);
})();
