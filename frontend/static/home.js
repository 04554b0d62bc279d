/* Home page: robots, campaigns, recent runs (with comparison links), new/simulated campaigns. */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill, link, table, num, date, badge } = RC;
  const RECENT = 30;
  let robots = [];
  let campaigns = [];
  let refreshTimer = null;

  function robotName(id) {
    const r = robots.find((x) => x.id === id);
    return r ? `${r.name} v${r.version}` : `robot #${id}`;
  }

  function campaignName(id) {
    const c = campaigns.find((x) => x.id === id);
    return c ? `#${id} ${c.name}` : `campaign #${id}`;
  }

  function renderRobots() {
    fill("robots-list", table([
      { label: "robot", cls: "wrap", render: (r) => link(`/robots/${r.id}`, `#${r.id} ${r.name}`) },
      { label: "ver.", num: true, render: (r) => `v${r.version}` },
      { label: "conv.", title: "convention", render: (r) => r.convention.toUpperCase() },
      { label: "joints", num: true, render: (r) => r.n_joints },
      { label: "state", render: (r) => (r.locked ? h("span", { class: "badge", title: "a run used this version: edits create a new version" }, "locked") : h("span", { class: "badge st-open" }, "editable")) },
      { label: "source", render: (r) => h("code", {}, r.source) },
    ], robots, { id: "robots-table", empty: "No robot yet: import one (built-in, robot file or DH table) with the form below." }));
  }

  function renderCampaigns() {
    fill("campaigns-list", table([
      { label: "id", num: true, render: (c) => link(`/campaigns/${c.id}`, `#${c.id}`) },
      { label: "name", cls: "wrap", render: (c) => link(`/campaigns/${c.id}`, c.name) },
      { label: "robot", cls: "wrap", render: (c) => link(`/robots/${c.robot_id}`, robotName(c.robot_id)) },
      { label: "instrument", render: (c) => c.instrument.replace("_", " ") },
      { label: "status", render: (c) => badge(c.status) },
      { label: "poses", num: true, render: (c) => c.n_poses },
      { label: "data", render: (c) => (c.has_orientation ? "pose (6D)" : "position") },
      { label: "created", render: (c) => date(c.created_at) },
    ], campaigns, { id: "campaigns-table", empty: robots.length ? "No campaign yet: create one or simulate one below." : "No campaign yet: import a robot first." }));
  }

  function renderRuns(runs) {
    const recent = runs.slice().reverse().slice(0, RECENT);
    const stat = (r, part, key) => {
      const v = r.summary && r.summary.validation && r.summary.validation[part];
      return v ? num(v[key], 3) : "—";
    };
    fill("runs-list", table([
      { label: "run", num: true, render: (r) => link(`/runs/${r.id}`, `#${r.id}`) },
      { label: "scheme", render: (r) => h("span", { title: RC.runTitle(r) }, RC.runScheme(r)) },
      { label: "status", render: (r) => badge(r.status) },
      { label: "robot", render: (r) => link(`/robots/${r.robot_id}`, robotName(r.robot_id)) },
      { label: "identified on", render: (r) => link(`/campaigns/${r.campaign_id}`, `campaign #${r.campaign_id}`, { title: campaignName(r.campaign_id) }) },
      { label: "validated on", render: (r) => (r.validation_campaign_id
        ? link(`/campaigns/${r.validation_campaign_id}`, `campaign #${r.validation_campaign_id}`, { title: campaignName(r.validation_campaign_id) })
        : h("span", { title: RC.validationText(r) }, `split ${Math.round(r.split.fraction * 100)}/${Math.round(100 - r.split.fraction * 100)}, seed ${r.split.seed}`)) },
      { label: "before mean", num: true, title: "nominal model, validation poses", render: (r) => stat(r, "before", "mean") },
      { label: "after mean", num: true, title: "this scheme's model, validation poses", render: (r) => stat(r, "after", "mean") },
      { label: "after RMS", num: true, render: (r) => stat(r, "after", "rms") },
      { label: "after max", num: true, render: (r) => stat(r, "after", "max") },
      { label: "mean reduction", num: true, title: "1 − after mean / before mean", render: (r) => {
        const v = r.summary && r.summary.validation;
        return v && v.before.mean > 0 ? RC.pct(100 * (1 - v.after.mean / v.before.mean)) : "—";
      } },
      { label: "finished", render: (r) => (r.finished_at ? date(r.finished_at) : h("span", { class: "muted" }, "created ", date(r.created_at))) },
    ], recent, { id: "runs-table", empty: "No run yet: open a campaign with measurements and start a run from its page." }));
    if (runs.length > RECENT) byId("runs-list").appendChild(h("p", { class: "hint" }, `Showing the ${RECENT} most recent of ${runs.length} runs.`));
    const groups = RC.comparableGroups(runs);
    fill("compare-links", groups.length ? h("strong", {}, "Compare schemes:") : null, groups.map((g) =>
      h("a", { href: RC.compareHref(g.runs.map((r) => r.id)), class: "compare-link", title: `runs validated on the same poses: ${g.text}` },
        `${g.text} — ${g.runs.map(RC.runLabel).join(", ")}`)));
    const busy = runs.some((r) => r.status === "queued" || r.status === "running");
    clearTimeout(refreshTimer);
    if (busy) refreshTimer = setTimeout(loadRuns, 2000);
  }

  async function loadRuns() {
    try {
      renderRuns((await api("/api/runs")).items);
    } catch (e) {
      RC.showError("runs-list", e, "GET /api/runs");
    }
  }

  function fillRobotSelects() {
    const items = robots.slice().reverse().map((r) => [r.id, `#${r.id} ${r.name} v${r.version}`]);
    for (const id of ["campaign-robot", "sim-robot"]) {
      const sel = byId(id);
      const keep = sel.value;
      if (items.length) RC.options(sel, items, keep || items[0][0]);
      else RC.options(sel, [["", "no robot yet: import one"]]);
    }
  }

  async function loadAll() {
    const [r, c] = await Promise.allSettled([api("/api/robots"), api("/api/campaigns"), RC.schemesReady]);
    if (r.status === "fulfilled") { robots = RC.useRobots(r.value.items); renderRobots(); } else RC.showError("robots-list", r.reason, "GET /api/robots");
    if (c.status === "fulfilled") { campaigns = c.value.items; renderCampaigns(); } else RC.showError("campaigns-list", c.reason, "GET /api/campaigns");
    fillRobotSelects();
    await loadRuns();
  }

  function numberOr(id, fallback) {
    const v = byId(id).value;
    return v === "" ? fallback : Number(v);
  }

  function initForms() {
    const cform = byId("campaign-form");
    cform.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.submitting(cform, byId("campaign-error"), async () => {
        if (!byId("campaign-robot").value) throw new Error("robot: import a robot first");
        const c = await api("/api/campaigns", { method: "POST", json: {
          name: byId("campaign-name").value.trim(), robot_id: Number(byId("campaign-robot").value),
          instrument: byId("campaign-instrument").value, frame_notes: byId("campaign-notes").value,
        } });
        window.location.href = RC.url(`/campaigns/${c.id}`);
      });
    });

    const sform = byId("simulate-form");
    sform.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.submitting(sform, byId("simulate-error"), async () => {
        if (!byId("sim-robot").value) throw new Error("robot: import a robot first");
        const body = {
          robot_id: Number(byId("sim-robot").value), name: byId("sim-name").value.trim(),
          n_poses: numberOr("sim-poses", 50), seed: numberOr("sim-seed", 0),
          instrument: { kind: byId("sim-kind").value, noise: byId("sim-noise").value,
            position_sigma_mm: numberOr("sim-pos-sigma", 0.02), rotation_sigma_deg: numberOr("sim-rot-sigma", 0) },
          errors: { length_mm: numberOr("sim-err-length", 0.5), angle_deg: numberOr("sim-err-angle", 0.03) },
        };
        const nv = numberOr("sim-validation", null);
        if (nv !== null) body.validation_poses = nv;
        const started = await api("/api/campaigns/simulate", { method: "POST", json: body });
        const box = RC.jobBox("simulate-job");
        const made = [started.campaign, started.validation_campaign].filter(Boolean);
        fill("simulate-status", box, h("p", { class: "links" }, "Campaigns:",
          made.map((c) => link(`/campaigns/${c.id}`, `#${c.id} ${c.name}`))));
        loadAll();
        const job = await RC.followJob(started.job.id, box.update);
        box.update(job);
        loadAll();
      });
    });
  }

  initForms();
  loadAll().finally(RC.ready);
})();
