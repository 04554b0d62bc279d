/* The run page's 3D view (window.RunViewer.render(runId)): asks the API to show the run in the
   viewer (POST /api/viewer; a GET when the token is missing), then embeds the viewer's page in
   an <iframe> behind a visible "loading the 3D view…" state that the iframe's load event hides
   (an error state when it does not load within LOAD_TIMEOUT_MS). */
(function () {
  "use strict";
  const RC = window.RC;
  const { api, h, byId, fill } = RC;
  const LOAD_TIMEOUT_MS = 30000;

  function embed(box, runId, src, note) {
    const status = h("p", { class: "state loading", id: "viewer-loading", role: "status" }, "Loading the 3D view…");
    const frame = h("iframe", { id: "viewer-frame", class: "viewer", src, title: `3D view of run ${runId}` });
    const shell = h("div", { class: "viewer-shell", id: "viewer-shell", dataset: { state: "loading" } }, status, frame);
    const timer = setTimeout(() => {
      if (shell.dataset.state !== "loading") return;
      shell.dataset.state = "error";
      fill(status, "The 3D view did not load: ", h("a", { href: src, target: "_blank", rel: "noopener" }, "open it in a new tab"), " or reload the page.");
      status.className = "state error";
    }, LOAD_TIMEOUT_MS);
    frame.addEventListener("load", () => {
      clearTimeout(timer);
      shell.dataset.state = "ready";
      status.hidden = true;
    });
    frame.addEventListener("error", () => {
      clearTimeout(timer);
      shell.dataset.state = "error";
      fill(status, "The 3D view could not be loaded from ", h("code", {}, src));
      status.className = "state error";
    });
    fill(box, h("p", { class: "hint", id: "viewer-status" }, "Served by the workbench's viser process (settings are this tab's own): ",
      h("a", { href: src, target: "_blank", rel: "noopener", id: "viewer-open" }, "open in a new tab"), note && h("span", { class: "muted" }, note)),
      shell);
  }

  async function render(runId) {
    const box = byId("viewer-box");
    try {
      // showing the run switches every open viewer tab: a write (it carries the token when one is set);
      // without the token the viewer is still shown, at the run it shows already
      let v, note = null;
      try {
        v = await api("/api/viewer", { method: "POST", json: { run_id: runId } });
      } catch (e) {
        if (!(e instanceof RC.ApiError && e.status === 401)) throw e;
        v = await api("/api/viewer");
        note = " (enter the API token at the top right to show this run: the viewer shows the run chosen last)";
      }
      if (!v || !v.url) throw new RC.ApiError(503, "the API gave no viewer URL", "GET", "/api/viewer");
      // a viewer reachable from other PCs asks for the token once (then it keeps a cookie)
      const src = v.token_required && RC.token() ? `${v.url}?token=${encodeURIComponent(RC.token())}` : v.url;
      embed(box, runId, src, note);
    } catch (e) {
      if (e instanceof RC.ApiError && e.status === 409) {
        // the run has no result yet: say so, and ask again once the job has finished
        fill(box, h("p", { class: "state empty", id: "viewer-status" }, "3D view: waiting for the run to finish"));
        return;
      }
      const off = e instanceof RC.ApiError && (e.status === 404 || e.status === 503);
      fill(box, h("p", { class: `state ${off ? "empty" : "error"}`, id: "viewer-status" },
        off ? "3D view not running" : "3D view unavailable: ", off ? h("span", { class: "muted" }, ` (the workbench's viewer is off or not started: ${e.detail})`) : e.message));
    }
  }

  window.RunViewer = { render };
})();
