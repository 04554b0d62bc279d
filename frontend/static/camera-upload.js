/* Campaign page, camera panel (window.CameraUpload): the image upload of a camera campaign —
   a zip of images, their joint table, the camera (intrinsics JSON, or a zip of calibration
   views) and the board — sent to POST /api/campaigns/{id}/images; then the `camera_import`
   job's progress and the per-image report (GET /api/campaigns/{id}/images). Nothing is
   detected here: the job does it, with OpenCV, in a solver process. */
(function () {
  "use strict";
  const RC = window.RC;
  const { h, byId, fill, num } = RC;
  /** board type -> the size fields it takes (ids `camera-board-<field>`) */
  const BOARD_FIELDS = {
    chessboard: ["cols", "rows", "square_mm"],
    circle_grid: ["cols", "rows", "spacing_mm", "diameter_mm"],
    charuco: ["cols", "rows", "square_mm", "marker_mm", "dictionary"],
  };
  const STATUS_CLASS = { ok: "ok", "not found": "warn", "too few points": "warn", "pnp failed": "warn" };

  let ctx = null;   // {campaignId, onImported(campaign)}

  function isCamera(campaign) { return campaign.instrument === "camera"; }

  /** Show the panel for camera campaigns only; the form only while the campaign is open. */
  function renderState(campaign) {
    const panel = byId("camera-panel");
    panel.hidden = !isCamera(campaign);
    if (panel.hidden) return;
    const open = campaign.status === "open";
    byId("camera-form").hidden = !open;
    // a camera campaign waiting for its images: this panel comes right under the header
    if (open && !campaign.n_poses) byId("campaign-head").after(panel);
    if (open) RC.clear("camera-closed");
    else fill("camera-closed", h("p", { class: "state note" }, "Closed: its poses are immutable; create a new camera campaign to import other images."));
  }

  // --- the form as sent ----------------------------------------------------------------------
  function boardType() { return byId("camera-board-type").value; }

  function syncBoard() {
    const wanted = BOARD_FIELDS[boardType()];
    document.querySelectorAll("#camera-board [data-board-field]").forEach((label) => {
      label.hidden = !wanted.includes(label.dataset.boardField);
    });
    const counted = { chessboard: "inner corners", circle_grid: "dots per row", charuco: "squares" }[boardType()];
    byId("camera-board-cols-label").textContent = `columns (${counted})`;
  }

  function syncCamera() {
    const given = byId("camera-source-intrinsics").checked;
    byId("camera-intrinsics").disabled = !given;
    byId("camera-calibration").disabled = given;
    byId("camera-distortion").disabled = given;
  }

  /** The board JSON part; throws naming a missing or bad size. */
  function boardJson() {
    const type = boardType();
    const board = { type };
    for (const f of BOARD_FIELDS[type]) {
      const raw = byId(`camera-board-${f}`).value.trim();
      if (f === "dictionary") { if (raw) board.dictionary = raw; continue; }
      const value = Number(raw);
      if (raw === "" || !Number.isFinite(value) || value <= 0) throw new Error(`board ${f}: expected a positive number, got ${raw === "" ? "nothing" : JSON.stringify(raw)}`);
      board[f] = ["cols", "rows"].includes(f) ? Math.round(value) : value;
    }
    return JSON.stringify(board);
  }

  function file(id, what) {
    const f = byId(id).files[0];
    if (!f) throw new Error(`${what}: choose a file`);
    return f;
  }

  /** The multipart body of POST /api/campaigns/{id}/images (field names: backend/api/routes/camera.py). */
  function formData() {
    const fd = new FormData();
    const images = file("camera-images", "images");
    const joints = file("camera-joints", "joint table");
    fd.append("images", images, images.name);
    fd.append("joints", joints, joints.name);
    if (byId("camera-joint-unit").value) fd.append("joint_unit", byId("camera-joint-unit").value);
    if (byId("camera-source-intrinsics").checked) {
      const intr = file("camera-intrinsics", "intrinsics JSON");
      fd.append("intrinsics", intr, intr.name);
    } else {
      const views = file("camera-calibration", "calibration views");
      fd.append("calibration_images", views, views.name);
      fd.append("distortion_model", byId("camera-distortion").value);
    }
    fd.append("board", boardJson());
    const rms = byId("camera-max-rms").value.trim();
    if (rms) fd.append("max_rms_px", rms);
    return fd;
  }

  // --- the report ---------------------------------------------------------------------------
  function cameraText(cam) {
    if (!cam) return null;
    const k = ["k1", "k2", "p1", "p2", "k3"].filter((x) => cam[x]).map((x) => `${x} ${RC.sig(cam[x], 4)}`).join(", ");
    const cal = cam.calibration;
    return h("p", { class: "hint", id: "camera-intrinsics-read" }, h("b", {}, cam.source === "calibrated" ? "Camera (calibrated from the views): " : "Camera (given): "),
      `${cam.width} × ${cam.height} px, fx ${num(cam.fx, 2)}, fy ${num(cam.fy, 2)}, cx ${num(cam.cx, 2)}, cy ${num(cam.cy, 2)} px` + (k ? `; ${k}` : ""),
      cal ? `; calibration RMS ${num(cal.rms_px, 3)} px on ${cal.n_used} of ${cal.n_images} views (${cal.model})` : "");
  }

  function renderImages(list) {
    const box = byId("camera-images-box");
    if (!list.items.length) {
      RC.empty(box, list.job_id ? "The last import reported no images." : "No images imported yet: upload them with the form.");
      return;
    }
    const c = list.counts || {};
    const parts = Object.entries(c).filter(([k, v]) => k !== "total" && v).map(([k, v]) => `${v} ${k}`);
    fill(box,
      h("p", { id: "camera-counts", dataset: { ok: String(c.ok || 0), total: String(c.total || list.items.length) } },
        h("b", {}, "Images: "), `${c.ok || 0} of ${c.total || list.items.length} measured a pose`, parts.length ? ` (${parts.join(", ")})` : "",
        list.job_id ? `; import job #${list.job_id}` : ""),
      cameraText(list.camera),
      RC.table([
        { label: "image", render: (r) => h("code", {}, r.file) },
        { label: "status", render: (r) => h("span", { class: `imgstatus ${STATUS_CLASS[r.status] || "bad"}`, dataset: { status: r.status } }, r.status) },
        { label: "board points", num: true, render: (r) => (r.n_points === null || r.n_points === undefined ? "—" : r.n_points) },
        { label: "reprojection RMS (px)", num: true, render: (r) => (r.reprojection_rms_px === null ? "—" : num(r.reprojection_rms_px, 3)) },
        { label: "reason", render: (r) => r.reason || "" },
      ], list.items, { id: "camera-images-table" }));
  }

  async function loadImages() {
    try {
      const list = await RC.api(`/api/campaigns/${ctx.campaignId}/images`);
      renderImages(list);
      return list;
    } catch (e) {
      RC.showError("camera-images-box", e, "GET images");
      return null;
    }
  }

  /** Follow an import job to its end, then show the report and hand the campaign back. */
  async function follow(jobId) {
    const box = RC.jobBox("camera-job");
    fill("camera-job-box", h("p", { class: "hint" }, `Import job #${jobId}: detection, pose fit and storage run in a solver process.`), box);
    let job;
    try {
      job = await RC.followJob(jobId, box.update);
    } catch (e) {
      RC.showError("camera-job-box", e, `Job #${jobId}`);
      return;
    }
    await loadImages();
    if (job.status === "succeeded") {
      try { ctx.onImported(await RC.api(`/api/campaigns/${ctx.campaignId}`)); } catch (e) { RC.showError("camera-error", e, "GET campaign"); }
    }
  }

  /** Wire the panel of a camera campaign: `options` {campaign, onImported(campaign)}. */
  async function setup(options) {
    renderState(options.campaign);
    if (!isCamera(options.campaign)) return;
    ctx = { campaignId: options.campaign.id, onImported: options.onImported };
    const form = byId("camera-form");
    byId("camera-board-type").addEventListener("change", syncBoard);
    form.querySelectorAll("input[name=camera-source]").forEach((r) => r.addEventListener("change", syncCamera));
    syncBoard();
    syncCamera();
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      RC.submitting(form, byId("camera-error"), async () => {
        const started = await RC.api(`/api/campaigns/${ctx.campaignId}/images`, { method: "POST", form: formData() });
        await follow(started.job.id);
      });
    });
    form.dataset.ready = "1";
    const list = await loadImages();
    // an import still running (the page was reloaded meanwhile): follow it
    if (list && list.job_id) {
      try {
        const job = await RC.api(`/api/jobs/${list.job_id}`);
        if (!RC.FINISHED.includes(job.status)) follow(job.id);
      } catch (e) { /* the report above is what there is */ }
    }
  }

  window.CameraUpload = { setup, renderState };
})();
