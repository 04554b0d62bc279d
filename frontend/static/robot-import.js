/* "Import a robot" form (home and robot pages): POST /api/robots from a built-in, a robocal
   robot file, a pasted DH/MDH table or a URDF; on 201 go to the new robot's page (which shows
   the import's warnings). */
(function () {
  "use strict";
  const { api, byId, options, submitting, url } = window.RC;

  function source(form) { return form.querySelector("input[name=source]:checked").value; }

  function showSource(form) {
    const s = source(form);
    form.querySelectorAll("[data-source]").forEach((el) => { el.hidden = el.dataset.source !== s; });
    byId("import-builtin-name").required = s === "builtin";
  }

  function builtinBody() {
    const body = { builtin: byId("import-builtin-name").value };
    const name = byId("import-display-name").value.trim();
    if (name) body.name = name;
    const tool = {};
    for (const k of ["x", "y", "z", "rx", "ry", "rz"]) {
      const v = byId(`import-tool-${k}`).value;
      if (v !== "") tool[k] = Number(v);
    }
    if (Object.keys(tool).length) body.tool = tool;
    return body;
  }

  async function fileBody() {
    const file = byId("import-file-input").files[0];
    const text = file ? await file.text() : byId("import-file-text").value;
    if (!text.trim()) throw new Error("robot file: choose a .json file or paste its content");
    let spec;
    try { spec = JSON.parse(text); } catch (e) {
      throw new Error(`robot file${file ? ` ${file.name}` : ""}: not valid JSON (${e.message})`);
    }
    return { robot_file: spec };
  }

  function dhBody() {
    const rows = byId("import-dh-rows").value;
    if (!rows.trim()) throw new Error("DH table: paste one row per joint (θ d a α)");
    const table = {
      convention: byId("import-dh-convention").value,
      units: { length: byId("import-dh-length").value, angle: byId("import-dh-angle").value },
      rows, name: byId("import-dh-name").value.trim() || "robot",
    };
    const beta = byId("import-dh-beta").value.trim();
    if (beta) {
      const joints = beta.split(/[\s,;]+/).filter(Boolean).map(Number);
      if (joints.some((j) => !Number.isInteger(j) || j < 1)) throw new Error(`MDH β joints: expected 1-based joint numbers such as "2", got "${beta}"`);
      table.beta_joints = joints;
    }
    return { dh_table: table };
  }

  async function urdfBody() {
    const file = byId("import-urdf-input").files[0];
    const text = file ? await file.text() : byId("import-urdf-text").value;
    if (!text.trim()) throw new Error("URDF: choose a .urdf file or paste its content");
    const tcp = byId("import-urdf-tcp").value.trim();
    const name = byId("import-urdf-name").value.trim();
    return { urdf: { text, tcp_link: tcp || null, name: name || null, as_mdh: byId("import-urdf-mdh").checked } };
  }

  function body(s) {
    if (s === "builtin") return builtinBody();
    if (s === "file") return fileBody();
    if (s === "urdf") return urdfBody();
    return dhBody();
  }

  async function init() {
    const form = byId("robot-import-form");
    if (!form) return;
    form.querySelectorAll("input[name=source]").forEach((r) => r.addEventListener("change", () => showSource(form)));
    showSource(form);
    try {
      const names = await api("/api/robots/builtin");
      options(byId("import-builtin-name"), names.map((n) => [n, n]), "rs010n");
    } catch (e) {
      options(byId("import-builtin-name"), [["", "(built-ins unavailable)"]]);
      window.RC.showError("robot-import-error", e, "GET /api/robots/builtin");
    }
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      submitting(form, byId("robot-import-error"), async () => {
        const robot = await api("/api/robots", { method: "POST", json: await body(source(form)) });
        window.location.href = url(`/robots/${robot.id}`);
      });
    });
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init); else init();
})();
