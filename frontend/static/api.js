/* Shared helpers of the dashboard pages (window.RC): REST calls with readable errors, the
   write token, DOM building, number formatting, CSV downloads of plotted numbers, Plotly
   defaults and following jobs. Numbers are shown as the API sends them, in the units it names
   (mm / deg); the scheme names come from GET /api/schemes, their labels and titles from each
   run's `scheme_label` and its robot's `schemes` (labelled by the robot's controller profile:
   "T-10" on an RS010N, "re-identified (24)" on a UR5), and which runs compare from each run's
   `validation_key`. No framework, no network access beyond the
   workbench. */
(function () {
  "use strict";

  const ROOT = (document.querySelector('meta[name="robocal-root"]') || {}).content || "";
  const TOKEN_KEY = "robocal.token";
  const BEFORE_LABEL = "before (nominal)";
  const SCHEMES = [];   // GET /api/schemes: [{name, label, title, needs_compensable}], in display order
  const ROBOT_SCHEMES = new Map();   // robot id -> RobotRead.schemes (labels of its controller profile)
  const FINISHED = ["succeeded", "failed", "cancelled"];

  // --- REST ------------------------------------------------------------------------------
  class ApiError extends Error {
    constructor(status, detail, method, path) {
      const what = status === 0 ? "no answer" : `HTTP ${status}`;
      let hint = "";
      if (status === 401) hint = " — enter the workbench's API token in the field at the top right and retry";
      super(`${what}: ${detail}${hint}`);
      this.status = status;
      this.detail = detail;
      this.method = method;
      this.path = path;
    }
  }

  function token() {
    try { return localStorage.getItem(TOKEN_KEY) || ""; } catch (e) { return ""; }
  }

  function setToken(value) {
    try {
      if (value) localStorage.setItem(TOKEN_KEY, value); else localStorage.removeItem(TOKEN_KEY);
    } catch (e) { /* storage disabled: the token lives only for this page */ }
    updateTokenState();
  }

  function detailOf(payload, resp) {
    if (payload && typeof payload === "object" && "detail" in payload) {
      const d = payload.detail;
      if (typeof d === "string") return d;
      if (Array.isArray(d)) return d.map((e) => `${(e.loc || []).join(".")}: ${e.msg}`).join("; ");
      return JSON.stringify(d);
    }
    if (typeof payload === "string" && payload.trim()) return payload.trim().slice(0, 600);
    return resp.statusText || "no detail given";
  }

  /** fetch ROOT + path; writes carry the Bearer token; non-2xx throws ApiError(detail). */
  async function api(path, opts) {
    const { method = "GET", json, form, accept = "application/json" } = opts || {};
    const headers = { Accept: accept };
    let body;
    if (json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(json); }
    else if (form !== undefined) body = form;
    if (method !== "GET" && token()) headers.Authorization = `Bearer ${token()}`;
    let resp;
    try {
      resp = await fetch(ROOT + path, { method, headers, body });
    } catch (e) {
      throw new ApiError(0, `${method} ${path}: the workbench did not answer (${e.message}); is the server running?`, method, path);
    }
    const type = resp.headers.get("content-type") || "";
    const payload = type.includes("json") ? await resp.json().catch(() => null) : await resp.text();
    if (!resp.ok) {
      if (resp.status === 401) flagToken();
      throw new ApiError(resp.status, detailOf(payload, resp), method, path);
    }
    return payload;
  }

  function url(path) { return ROOT + path; }

  // --- DOM -------------------------------------------------------------------------------
  /** h("td", {class: "num", title: "…"}, "text", node, [more]) — text is never parsed as HTML. */
  function h(tag, attrs, ...children) {
    const el = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === null || v === undefined || v === false) continue;
      if (k === "class") el.className = v;
      else if (k === "text") el.textContent = v;
      else if (k === "dataset") Object.assign(el.dataset, v);
      else if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
      else if (k === "value") el.value = v;
      else if (v === true) el.setAttribute(k, "");
      else el.setAttribute(k, v);
    }
    append(el, children);
    return el;
  }

  function append(el, children) {
    for (const c of children.flat(Infinity)) {
      if (c === null || c === undefined || c === false) continue;
      el.appendChild(c instanceof Node ? c : document.createTextNode(String(c)));
    }
    return el;
  }

  function byId(id) { return document.getElementById(id); }

  function fill(el, ...children) {
    if (typeof el === "string") el = byId(el);
    el.replaceChildren();
    return append(el, children);
  }

  function loading(el, what) { return fill(el, h("p", { class: "state loading" }, `Loading ${what || ""}…`)); }

  function empty(el, ...message) { return fill(el, h("p", { class: "state empty" }, ...message)); }

  function errorBox(err, prefix) {
    const text = err instanceof Error ? err.message : String(err);
    return h("div", { class: "state error", role: "alert" }, prefix ? h("strong", {}, `${prefix}: `) : null, text);
  }

  /** Replace el's content by the error (the API's `detail`, verbatim). */
  function showError(el, err, prefix) {
    if (typeof el === "string") el = byId(el);
    if (!(err instanceof ApiError)) console.error(err);
    return fill(el, errorBox(err, prefix));
  }

  function clear(el) { if (typeof el === "string") el = byId(el); if (el) el.replaceChildren(); return el; }

  function link(path, text, attrs) { return h("a", Object.assign({ href: url(path) }, attrs || {}), text); }

  /** A table: columns [{label, title, num, render(row) -> text|node}], rows; `empty` text when none. */
  function table(columns, rows, opts) {
    const o = opts || {};
    if (!rows.length && o.empty) return h("p", { class: "state empty" }, o.empty);
    const head = h("tr", {}, columns.map((c) => h("th", { class: c.num ? "num" : null, title: c.title || null }, c.label)));
    const body = rows.map((r, i) => h("tr", { class: o.rowClass ? o.rowClass(r, i) : null },
      columns.map((c) => {
        const v = c.render(r, i);
        return h("td", { class: c.num ? "num" : (c.cls || null) }, v === null || v === undefined ? "—" : v);
      })));
    return h("table", { id: o.id || null, class: `grid ${o.cls || ""}` }, h("thead", {}, head), h("tbody", {}, body));
  }

  // --- formatting --------------------------------------------------------------------------
  function finite(v) { return typeof v === "number" && Number.isFinite(v); }

  /** Fixed decimals; "—" for missing values. */
  function num(v, d) { return finite(v) ? v.toFixed(d === undefined ? 3 : d) : "—"; }

  /** Significant digits, plain notation for 1e-4 … 1e6. */
  function sig(v, p) {
    if (!finite(v)) return "—";
    if (v === 0) return "0";
    const a = Math.abs(v);
    if (a >= 1e-4 && a < 1e6) return Number(v.toPrecision(p || 3)).toString();
    return v.toExponential((p || 3) - 1);
  }

  /** Decimals that show a value at the resolution of its standard deviation (2 digits of σ). */
  function decimalsFor(sigma, fallback) {
    if (!finite(sigma) || sigma <= 0) return fallback === undefined ? 4 : fallback;
    return Math.max(1, Math.min(9, 1 - Math.floor(Math.log10(sigma))));
  }

  function pct(v, d) { return finite(v) ? `${v.toFixed(d === undefined ? 1 : d)} %` : "—"; }

  /** Local time "YYYY-MM-DD HH:MM" (with seconds when `seconds`), as a <time> with the ISO string on hover. */
  function date(iso, seconds) {
    if (!iso) return "—";
    const t = new Date(iso);
    if (Number.isNaN(t.getTime())) return iso;
    const p = (n) => String(n).padStart(2, "0");
    const text = `${t.getFullYear()}-${p(t.getMonth() + 1)}-${p(t.getDate())} ${p(t.getHours())}:${p(t.getMinutes())}` +
      (seconds ? `:${p(t.getSeconds())}` : "");
    return h("time", { datetime: iso, title: iso }, text);
  }

  /** Remember robots' scheme labels (RobotRead.schemes) for the labels of their runs; returns the list. */
  function useRobots(robots) {
    for (const r of robots || []) if (r && Array.isArray(r.schemes)) ROBOT_SCHEMES.set(r.id, r.schemes);
    return robots;
  }

  /** The scheme `name` as robot `robotId` labels it (when its schemes are known), else the generic one. */
  function schemeOf(name, robotId) {
    const own = ROBOT_SCHEMES.get(robotId);
    return (own && own.find((s) => s.name === name)) || SCHEMES.find((s) => s.name === name) || null;
  }

  function schemeLabel(name, robotId) { return name === "before" ? BEFORE_LABEL : (schemeOf(name, robotId) || { label: name }).label; }

  function schemeTitle(name, robotId) { return (schemeOf(name, robotId) || { title: "" }).title; }

  /** A run's scheme label: the API's `scheme_label` (its robot's controller names it). */
  function runScheme(run) { return run.scheme_label || schemeLabel(run.scheme, run.robot_id); }

  function runTitle(run) { return schemeTitle(run.scheme, run.robot_id); }

  /** Position of a scheme in the API's order (unknown names last). */
  function schemeOrder(name) { const i = SCHEMES.findIndex((s) => s.name === name); return i < 0 ? SCHEMES.length : i; }

  /** Resolves once the scheme table is read (pages await it before rendering labels). */
  const schemesReady = api("/api/schemes")
    .then((d) => { SCHEMES.splice(0, SCHEMES.length, ...d.items); return SCHEMES; })
    .catch((e) => { console.error("GET /api/schemes:", e); return SCHEMES; });

  function runLabel(run) { return `#${run.id} ${runScheme(run)}`; }

  function badge(status) {
    const s = status || "unknown";
    return h("span", { class: `badge st-${s}` }, s);
  }

  function validationText(run) {
    if (run.validation_campaign_id !== null && run.validation_campaign_id !== undefined) return `validation campaign #${run.validation_campaign_id}`;
    const s = run.split || {};
    return `split of campaign #${run.campaign_id} (${Math.round((s.fraction || 0) * 100)} % identify, seed ${s.seed})`;
  }

  /** Groups of ≥ 2 succeeded runs with the same `validation_key` (what the API compares): [{key, text, runs}]. */
  function comparableGroups(runs) {
    const groups = new Map();
    for (const r of runs) {
      if (r.status !== "succeeded" || !r.validation_key) continue;
      const k = r.validation_key;
      if (!groups.has(k)) groups.set(k, { key: k, text: validationText(r), runs: [] });
      groups.get(k).runs.push(r);
    }
    return [...groups.values()].filter((g) => g.runs.length >= 2);
  }

  function compareHref(ids) { return url(`/compare?ids=${ids.join(",")}`); }

  // --- CSV ---------------------------------------------------------------------------------
  function csvCell(v) {
    if (v === null || v === undefined) return "";
    const s = typeof v === "number" ? (Number.isFinite(v) ? String(v) : "") : String(v);
    return /[",\n\r]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
  }

  function toCsv(header, rows) {
    return [header, ...rows].map((r) => r.map(csvCell).join(",")).join("\n") + "\n";
  }

  function download(filename, text, type) {
    const blob = new Blob([text], { type: type || "text/csv;charset=utf-8" });
    const a = h("a", { href: URL.createObjectURL(blob), download: filename });
    document.body.appendChild(a);
    a.click();
    setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
  }

  /** A button that downloads getData() -> {header, rows} as CSV (exactly the plotted numbers). */
  function csvButton(id, filename, getData, label) {
    return h("button", {
      id, type: "button", class: "csv", title: `download the numbers as ${filename}`,
      onclick: () => { const d = getData(); download(filename, toCsv(d.header, d.rows)); },
    }, label || "Download CSV");
  }

  // --- plots -------------------------------------------------------------------------------
  const COLORS = { before: "#8a8f98", frames: "#17a2b8", full: "#1f5fbf", d10: "#e07b00", t10: "#2e9e44", target: "#8e44ad" };
  const EXTRA = ["#c0392b", "#6d4c41", "#d81b60", "#00897b", "#5e35b1", "#7cb342"];

  function baseLayout(extra) {
    return Object.assign({
      font: { family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size: 12, color: "#1d2330" },
      margin: { l: 62, r: 16, t: 30, b: 50 },
      paper_bgcolor: "#ffffff", plot_bgcolor: "#ffffff",
      hoverlabel: { font: { size: 12 } },
    }, extra || {});
  }

  const CONFIG = { displaylogo: false, responsive: true, modeBarButtonsToRemove: ["select2d", "lasso2d"] };

  // the page loads Plotly with `defer` (<script id="plotly-js">): it arrives after this script
  // and usually after the page's first data; plot() waits for it, ready() for the plots
  const plotlyTag = document.getElementById("plotly-js");
  const plotlyLoaded = window.Plotly || !plotlyTag ? Promise.resolve() : new Promise((resolve) => {
    plotlyTag.addEventListener("load", resolve);
    plotlyTag.addEventListener("error", resolve);
  });
  const drawing = new Set();

  function plot(id, traces, layout) {
    const el = typeof id === "string" ? byId(id) : id;
    const done = plotlyLoaded.then(() => {
      if (!window.Plotly) {
        fill(el, errorBox(new Error(`the Plotly bundle did not load (GET ${plotlyTag ? plotlyTag.getAttribute("src") : "no Plotly script on this page"})`)));
        return null;
      }
      return window.Plotly.newPlot(el, traces, baseLayout(layout), CONFIG);
    });
    drawing.add(done);
    return done.finally(() => drawing.delete(done));
  }

  function axis(title, extra) {
    return Object.assign({ title: { text: title }, gridcolor: "#e6e9ef", zerolinecolor: "#b8bfcc", automargin: true }, extra || {});
  }

  // --- jobs --------------------------------------------------------------------------------
  /** Follow a job until it finished, calling onUpdate(job) on each change; resolves with the
      final job. The server pushes the changes (GET /api/jobs/{id}/events, an EventSource);
      without EventSource, or when the stream is refused or keeps failing, GET /api/jobs/{id}
      is polled every `interval` ms instead. */
  function followJob(jobId, onUpdate, interval) {
    return new Promise((resolve, reject) => {
      const poll = () => {
        const every = interval || 500;
        let failures = 0;
        const tick = async () => {
          try {
            const job = await api(`/api/jobs/${jobId}`);
            failures = 0;
            onUpdate(job);
            if (FINISHED.includes(job.status)) return resolve(job);
          } catch (e) {
            if (++failures >= 10 || (e instanceof ApiError && e.status === 404)) return reject(e);
          }
          setTimeout(tick, every);
        };
        tick();
      };
      if (typeof EventSource !== "function") { poll(); return; }
      const source = new EventSource(url(`/api/jobs/${jobId}/events`));
      let errors = 0;
      const onJob = (ev) => {
        let job;
        try { job = JSON.parse(ev.data); } catch (e) { return; }
        errors = 0;
        onUpdate(job);
        if (FINISHED.includes(job.status)) { source.close(); resolve(job); }
      };
      source.addEventListener("job", onJob);
      source.addEventListener("done", onJob);
      source.onerror = () => {
        // the server ends a long stream and the browser reconnects by itself (CONNECTING), and
        // the new stream starts with the job's state; refused (404, no event stream: CLOSED) or
        // failing again and again (a proxy that cuts it): poll instead
        if (source.readyState === EventSource.CLOSED || ++errors >= 3) { source.close(); poll(); }
      };
    });
  }

  /** Progress widget for a job: ids `${prefix}-progress` (<progress>, value 0–1), `-percent`,
      `-status`, `-message`, `-error` (the job's error text when it failed). */
  function jobBox(prefix) {
    const bar = h("progress", { id: `${prefix}-progress`, max: "1", value: "0" });
    const percent = h("span", { id: `${prefix}-percent`, class: "num" }, "0 %");
    const status = h("span", { id: `${prefix}-status` }, badge("queued"));
    const message = h("span", { id: `${prefix}-message`, class: "muted" }, "waiting for a solver process…");
    const error = h("div", { id: `${prefix}-error`, class: "state error", role: "alert", hidden: true });
    const root = h("div", { class: "jobbox", id: `${prefix}-box` }, h("div", { class: "jobline" }, status, bar, percent, message), error);
    root.update = (job) => {
      const p = finite(job.progress) ? job.progress : 0;
      bar.value = job.status === "succeeded" ? 1 : p;
      bar.dataset.status = job.status;
      percent.textContent = `${Math.round((job.status === "succeeded" ? 1 : p) * 100)} %`;
      fill(status, badge(job.status));
      message.textContent = job.message || (job.status === "queued" ? "waiting for a solver process…" : "");
      if (job.status === "failed" || job.status === "cancelled") {
        error.hidden = false;
        fill(error, h("strong", {}, `Job #${job.id} ${job.status}: `),
          job.error || (job.status === "cancelled" ? "cancelled on request" : "no error text recorded"));
      } else {
        error.hidden = true;
      }
    };
    return root;
  }

  // --- forms -------------------------------------------------------------------------------
  /** Disable a form's submit while `work()` runs; show its error (or clear) in `errorEl`. */
  async function submitting(form, errorEl, work) {
    const buttons = form.querySelectorAll("button[type=submit], input[type=submit]");
    buttons.forEach((b) => { b.disabled = true; });
    clear(errorEl);
    try {
      return await work();
    } catch (e) {
      showError(errorEl, e);
      return undefined;
    } finally {
      buttons.forEach((b) => { b.disabled = false; });
    }
  }

  function options(select, items, selected) {
    fill(select, items.map(([value, text]) => h("option", { value: String(value), selected: String(value) === String(selected) }, text)));
    return select;
  }

  /** Mark the page as rendered (body[data-ready="1"]): a hook for browser tests, set once
      the page's data was fetched and drawn (or its error shown). */
  function ready() {
    Promise.allSettled([...drawing]).then(() => { document.body.dataset.ready = "1"; });
  }

  // --- token in the header -----------------------------------------------------------------
  function updateTokenState() {
    const state = byId("token-state");
    if (!state) return;
    state.textContent = token() ? "token saved in this browser" : "no token";
    state.className = token() ? "ok" : "muted";
  }

  function flagToken() {
    const form = byId("token-form");
    if (form) form.classList.add("need");
    const input = byId("token-input");
    if (input && !token()) input.focus();
  }

  function initToken() {
    const form = byId("token-form");
    if (!form) return;
    const input = byId("token-input");
    form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      setToken(input.value.trim());
      input.value = "";
      form.classList.remove("need");
    });
    byId("token-clear").addEventListener("click", () => { setToken(""); input.value = ""; });
    updateTokenState();
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", initToken);
  else initToken();

  window.RC = {
    ROOT, SCHEMES, FINISHED, COLORS, EXTRA, ApiError,
    api, url, token, setToken, h, append, byId, fill, loading, empty, errorBox, showError, clear, link, table,
    finite, num, sig, decimalsFor, pct, date, schemesReady, useRobots, schemeLabel, schemeTitle, schemeOrder,
    runScheme, runTitle, runLabel, badge,
    validationText, comparableGroups, compareHref,
    toCsv, download, csvButton, plot, axis, baseLayout, followJob, jobBox, submitting, options, ready,
  };
})();
