// Tumbleweed dashboard: key handling, live refresh, run submission with problem details.
(function () {
  "use strict";
  const COOKIE = "tw_api_key";
  const API = document.body.dataset.api || "/v1";

  function getKey() {
    const m = document.cookie.split("; ").find((c) => c.startsWith(COOKIE + "="));
    return m ? decodeURIComponent(m.slice(COOKIE.length + 1)) : null;
  }
  function setKey(k) {
    document.cookie = COOKIE + "=" + encodeURIComponent(k) + "; path=/; SameSite=Strict; max-age=" + 30 * 86400;
  }
  function headers(extra) {
    const h = Object.assign({ Accept: "application/json, application/problem+json" }, extra || {});
    const k = getKey();
    if (k) h["X-API-Key"] = k;
    return h;
  }
  function toLogin() {
    location.href = "/ui/login?next=" + encodeURIComponent(location.pathname + location.search);
  }
  async function problemOf(resp) {
    try { return await resp.json(); } catch (e) { return { status: resp.status, title: resp.statusText, detail: "" }; }
  }
  function showProblem(el, p) {
    el.hidden = false;
    el.textContent = "";
    const h = document.createElement("b");
    h.textContent = (p.status ? p.status + " · " : "") + (p.title || "Error");
    el.appendChild(h);
    if (p.detail) el.appendChild(document.createTextNode(": " + p.detail));
    return el;
  }

  // ---------------------------------------------------------------- login
  const login = document.getElementById("login-form");
  if (login) {
    login.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      const key = document.getElementById("api-key").value.trim();
      const r = await fetch("/ui/whoami", { headers: { "X-API-Key": key } });
      if (r.ok) {
        setKey(key);
        location.href = login.dataset.next || "/ui";
      } else {
        showProblem(document.getElementById("login-error"), await problemOf(r));
      }
    });
  }
  document.querySelectorAll("[data-logout]").forEach((a) => a.addEventListener("click", () => {
    document.cookie = COOKIE + "=; path=/; SameSite=Strict; max-age=0";
  }));

  // ---------------------------------------------------------------- sortable tables
  // click a header with data-col: sort by that column (numbers numerically, "—" last); the order
  // survives the live refresh of the table (kept per table id)
  const sortState = {};
  function cellValue(tr, col) {
    const td = tr.children[col];
    const t = td ? td.textContent.trim() : "";
    const n = parseFloat(t.replace(/\s*±.*$/, ""));
    return { t, n: Number.isFinite(n) && /^[-+]?[\d.]/.test(t) ? n : null };
  }
  function applySort(table) {
    const st = sortState[table.id];
    if (!st) return;
    const body = table.tBodies[0];
    const rows = [...body.rows];
    rows.sort((a, b) => {
      const x = cellValue(a, st.col), y = cellValue(b, st.col);
      const xm = x.t === "—" || x.t === "", ym = y.t === "—" || y.t === "";
      if (xm !== ym) return xm ? 1 : -1;  // no value: last in either direction
      if (x.n !== null && y.n !== null) return st.dir * (x.n - y.n);
      return st.dir * x.t.localeCompare(y.t, undefined, { numeric: true });
    });
    rows.forEach((r) => body.appendChild(r));
    table.querySelectorAll("th[data-col]").forEach((th) => {
      th.setAttribute("aria-sort", parseInt(th.dataset.col, 10) === st.col ? (st.dir > 0 ? "ascending" : "descending") : "none");
    });
  }
  document.addEventListener("click", (ev) => {
    const th = ev.target.closest("table.sortable th[data-col]");
    if (!th) return;
    const table = th.closest("table");
    const col = parseInt(th.dataset.col, 10);
    const prev = sortState[table.id];
    sortState[table.id] = { col, dir: prev && prev.col === col ? -prev.dir : 1 };
    applySort(table);
  });

  // ---------------------------------------------------------------- live refresh
  document.querySelectorAll("[data-refresh-url]").forEach((el) => {
    const ms = parseInt(el.dataset.refreshMs || "2000", 10);
    const state = document.getElementById("refresh-state");
    let busy = false;
    async function tick() {
      if (busy || document.hidden) return;
      busy = true;
      try {
        const r = await fetch(el.dataset.refreshUrl, { headers: headers(), cache: "no-store" });
        if (r.status === 401) return toLogin();
        if (!r.ok) { if (state) state.textContent = "refresh failed: " + r.status; return; }
        const checked = new Set([...el.querySelectorAll("input[name=ids]:checked")].map((i) => i.value));
        el.innerHTML = await r.text();
        el.querySelectorAll("table.sortable").forEach(applySort);
        el.querySelectorAll("input[name=ids]").forEach((i) => { i.checked = checked.has(i.value); });
        el.dataset.refreshedAt = String(Date.now());
        el.dataset.refreshCount = String(parseInt(el.dataset.refreshCount || "0", 10) + 1);
        if (state) state.textContent = "· updated " + new Date().toLocaleTimeString();
        const st = r.headers.get("X-Run-Status");
        if (el.hasAttribute("data-reload-on-terminal") && ["succeeded", "failed", "canceled"].includes(st)) {
          clearInterval(timer);
          location.reload();
        }
      } catch (e) {
        if (state) state.textContent = "refresh failed: " + e;
      } finally { busy = false; }
    }
    const timer = setInterval(tick, ms);
  });

  // ---------------------------------------------------------------- compare
  const cmp = document.getElementById("compare-form");
  if (cmp) {
    cmp.addEventListener("submit", (ev) => {
      const n = cmp.querySelectorAll("input[name=ids]:checked").length;
      if (n < 2) { ev.preventDefault(); alert("Tick two or more runs to compare."); }
    });
  }
  const showAll = document.getElementById("show-all-params");
  if (showAll) {
    showAll.addEventListener("change", () => document.getElementById("compare-params").classList.toggle("only-diff", !showAll.checked));
  }

  // ---------------------------------------------------------------- cancel
  document.querySelectorAll("[data-cancel]").forEach((b) => b.addEventListener("click", async () => {
    if (!confirm("Cancel this run?")) return;
    const r = await fetch(API + "/runs/" + b.dataset.cancel, { method: "DELETE", headers: headers() });
    if (r.ok) location.reload();
    else showProblem(document.getElementById("action-problem"), await problemOf(r));
  }));

  // ---------------------------------------------------------------- archive / delete (owner or admin)
  // delegated: the run list's rows are replaced by the live refresh
  document.addEventListener("click", async (ev) => {
    const arch = ev.target.closest("[data-archive]");
    const purge = ev.target.closest("[data-purge]");
    if (!arch && !purge) return;
    const box = document.getElementById("action-problem") || document.getElementById("refresh-state");
    let r;
    if (arch) {
      const on = arch.dataset.archived !== "true";
      r = await fetch(API + "/runs/" + arch.dataset.archive + "/archive", { method: on ? "PUT" : "DELETE", headers: headers() });
    } else {
      if (!confirm("Delete run " + purge.dataset.short + " with its products? This cannot be undone.")) return;
      r = await fetch(API + "/runs/" + purge.dataset.purge + "/purge", { method: "POST", headers: headers() });
    }
    if (r.status === 401) return toLogin();
    if (!r.ok) { if (box) showProblem(box, await problemOf(r)); return; }
    if (purge && purge.dataset.after) location.href = purge.dataset.after;
    else location.reload();
  });
  // ---------------------------------------------------------------- study case run in full
  // delegated: the study's case table is replaced by the live refresh
  document.addEventListener("click", async (ev) => {
    const b = ev.target.closest("[data-run-case]");
    if (!b) return;
    b.disabled = true;
    const r = await fetch(API + "/studies/" + b.dataset.runCase + "/run", { method: "POST", headers: headers() });
    if (r.status === 401) return toLogin();
    if (!r.ok) {
      b.disabled = false;
      showProblem(document.getElementById("study-problem"), await problemOf(r));
      return;
    }
    location.href = "/ui/runs/" + (await r.json()).id;
  });
  // ---------------------------------------------------------------- optimisation front: compare points
  // each ticked point is run in full (200: its run exists already), then the runs are compared
  document.addEventListener("change", (ev) => {
    if (!ev.target.matches || !ev.target.matches("[data-compare-case]")) return;
    const btn = document.getElementById("front-compare");
    if (btn) btn.disabled = document.querySelectorAll("[data-compare-case]:checked").length < 2;
  });
  document.addEventListener("click", async (ev) => {
    const b = ev.target.closest("#front-compare");
    if (!b) return;
    const picked = [...document.querySelectorAll("[data-compare-case]:checked")].map((x) => x.dataset.compareCase);
    if (picked.length < 2) return;
    b.disabled = true;
    const ids = [];
    for (const c of picked) {
      const r = await fetch(API + "/studies/" + c + "/run", { method: "POST", headers: headers() });
      if (r.status === 401) return toLogin();
      if (!r.ok) {
        b.disabled = false;
        showProblem(document.getElementById("study-problem"), await problemOf(r));
        return;
      }
      ids.push((await r.json()).id);
    }
    location.href = "/ui/compare?ids=" + ids.join(",");
  });
  const expand = document.getElementById("expand-all");
  if (expand) {
    expand.addEventListener("click", (ev) => {
      ev.preventDefault();
      const all = [...document.querySelectorAll("details.section")];
      const open = !all.every((d) => d.open);
      all.forEach((d) => { d.open = open; });
      expand.textContent = open ? "collapse all" : "expand all";
    });
  }
  // a link to a section opens it
  function openHash() {
    const el = location.hash && document.getElementById(location.hash.slice(1));
    if (el && el.tagName === "DETAILS") el.open = true;
  }
  window.addEventListener("hashchange", openHash);
  openHash();
  const baseSel = document.getElementById("baseline-select");
  if (baseSel) baseSel.addEventListener("change", () => baseSel.form.submit());

  // ---------------------------------------------------------------- new run / clone form
  const form = document.getElementById("run-form");
  if (!form) return;
  const inputs = [...form.querySelectorAll("[data-param]")];
  function markChanged(el) {
    el.closest(".field").classList.toggle("changed", el.value !== el.dataset.initial);
  }
  inputs.forEach((el) => { el.addEventListener("input", () => markChanged(el)); el.addEventListener("change", () => markChanged(el)); });
  form.querySelectorAll("fieldset.collapsed legend").forEach((lg) => lg.addEventListener("click", () => lg.parentElement.classList.toggle("collapsed")));
  form.querySelectorAll("fieldset legend").forEach((lg) => { if (!lg.parentElement.classList.contains("collapsed")) lg.addEventListener("click", () => lg.parentElement.classList.toggle("collapsed")); });

  function value(el) {
    const kind = el.dataset.kind, raw = el.value.trim();
    if (kind === "bool") return raw === "true";
    if (kind === "choice") { try { return JSON.parse(raw); } catch (e) { return raw; } }
    if (raw === "" && el.dataset.nullable === "true") return null;
    if (kind === "int" || kind === "float") {
      const n = Number(raw);
      return raw !== "" && Number.isFinite(n) ? n : raw; // not a number: the server names the field
    }
    if (kind === "json") { try { return JSON.parse(raw); } catch (e) { return raw; } }
    return raw;
  }
  function body() {
    const out = {};
    for (const el of inputs) {
      const path = el.dataset.param.split(".");
      let o = out;
      for (const p of path.slice(0, -1)) o = o[p] = o[p] || {};
      o[path[path.length - 1]] = value(el);
    }
    const lab = document.getElementById("labels-input");
    if (lab && lab.value.trim()) {
      const d = {};
      lab.value.split(",").map((s) => s.trim()).filter(Boolean).forEach((s) => {
        const i = s.indexOf("=");
        if (i < 0) d[s] = ""; else d[s.slice(0, i).trim()] = s.slice(i + 1).trim();
      });
      out.labels = d;
    }
    return out;
  }
  function fieldFor(name) {
    // "mission.spawn.points[0].lat_deg" -> the input of "mission.spawn.points"
    let n = name;
    while (n) {
      const el = form.querySelector('[data-param="' + CSS.escape(n) + '"]');
      if (el) return el;
      const cut = Math.max(n.lastIndexOf("."), n.lastIndexOf("["));
      if (cut <= 0) break;
      n = n.slice(0, cut);
    }
    return null;
  }
  function clearErrors() {
    form.querySelectorAll(".field.invalid").forEach((f) => f.classList.remove("invalid"));
    form.querySelectorAll(".field-error").forEach((e) => { e.textContent = ""; });
    form.querySelectorAll("[aria-invalid]").forEach((e) => e.removeAttribute("aria-invalid"));
    document.getElementById("form-problem").hidden = true;
  }
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearErrors();
    const btn = document.getElementById("submit-run"), state = document.getElementById("submit-state");
    btn.disabled = true; state.textContent = "submitting…";
    try {
      const r = await fetch(API + "/runs", { method: "POST", headers: headers({ "Content-Type": "application/json" }),
                                             body: JSON.stringify(body()) });
      if (r.status === 202 || r.status === 200) {
        const run = await r.json();
        location.href = "/ui/runs/" + run.id + (run.deduplicated ? "?dedup=1" : "");
        return;
      }
      if (r.status === 401) return toLogin();
      const p = await problemOf(r);
      const box = showProblem(document.getElementById("form-problem"), p);
      const unmatched = document.createElement("ul");
      let first = null;
      for (const e of p.errors || []) {
        const el = fieldFor(e.field || "");
        if (el) {
          const f = el.closest(".field");
          f.classList.add("invalid");
          el.setAttribute("aria-invalid", "true");
          const span = f.querySelector(".field-error");
          span.textContent = (span.textContent ? span.textContent + "; " : "") + (e.field !== el.dataset.param ? e.field + ": " : "") + e.message;
          const fs = f.closest("fieldset"); if (fs) fs.classList.remove("collapsed");
          first = first || el;
        } else {
          const li = document.createElement("li");
          li.textContent = (e.field || "body") + ": " + e.message;
          unmatched.appendChild(li);
        }
      }
      if (unmatched.children.length) box.appendChild(unmatched);
      (first || box).scrollIntoView({ block: "center" });
      if (first) first.focus();
      state.textContent = "";
    } catch (e) {
      showProblem(document.getElementById("form-problem"), { title: "Network error", detail: String(e) });
      state.textContent = "";
    } finally { btn.disabled = false; }
  });
})();
