// The participant's page: it renders whatever state the server returns and sends the answers back.
// A reload resumes from the server's state (the token is kept in localStorage); nothing here
// knows, or shows, which condition the participant is in.
"use strict";
const app = document.getElementById("app");
const params = new URLSearchParams(location.search);
const pid = params.get("PROLIFIC_PID");
const tokenKey = "mentalist-token:" + (pid || "");
if (params.get("new") === "1") localStorage.removeItem(tokenKey);
let token = localStorage.getItem(tokenKey);

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function api(method, path, body) {
  // Retries with backoff while the server is unreachable: an answer is never dropped on the floor.
  for (let attempt = 0; ; attempt++) {
    let res;
    try {
      res = await fetch(path, {
        method,
        headers: body === undefined ? {} : { "content-type": "application/json" },
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (e) {
      res = null;
    }
    if (res && res.status < 500) {
      const data = res.status === 204 ? null : await res.json();
      return { status: res.status, data };
    }
    show(el("p", { class: "muted" }, "Connection lost; trying again…"), true);
    await sleep(Math.min(8000, 300 * 2 ** attempt));
  }
}

function el(tag, attrs, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined && v !== false) node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c !== null && c !== undefined) node.append(c);
  return node;
}

function show(node, append) {
  if (!append) app.replaceChildren();
  app.append(node);
}

const P = (path) => "/api/p/" + token + path;

async function boot() {
  let st = null;
  if (token && !pid) {
    const r = await api("GET", P("/state"));
    if (r.status === 200) st = r.data;
  }
  if (!st) {
    const ids = {};
    for (const k of ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]) if (params.get(k)) ids[k] = params.get(k);
    const r = await api("POST", "/api/sessions", ids);
    if (r.status !== 201) return fail(r);
    token = r.data.token;
    localStorage.setItem(tokenKey, token);
    st = r.data.state;
  }
  render(st);
}

function fail(r) {
  show(el("p", { class: "error" }, (r.data && r.data.detail ? String(r.data.detail) : "Something went wrong") + ". Please reload the page."));
}

async function step(method, path, body) {
  const r = await api(method, P(path), body);
  if (r.status === 409) return render((await api("GET", P("/state"))).data);
  if (r.status >= 400) return fail(r);
  render(r.data);
}

function render(st) {
  document.title = st.title;
  const h = el("h1", {}, st.title);
  if (st.stage === "consent") {
    show(h);
    show(el("p", { class: "text" }, st.text), true);
    show(el("button", { id: "agree", onclick: () => step("POST", "/consent", { agree: true }) }, st.agree), true);
    show(el("button", { id: "decline", onclick: () => step("POST", "/consent", { agree: false }) }, "I do not agree"), true);
  } else if (st.stage === "instructions") {
    show(h);
    show(el("p", { class: "text" }, st.text), true);
    show(el("button", { id: "continue", onclick: () => step("POST", "/instructions", {}) }, "Continue"), true);
  } else if (st.stage === "item") {
    renderItem(st);
  } else if (st.stage === "debrief") {
    const ta = el("textarea", { id: "comments", maxlength: 5000 });
    show(h);
    show(el("p", { class: "text" }, st.text), true);
    show(ta, true);
    show(el("button", { id: "finish", onclick: () => step("POST", "/debrief", { comments: ta.value }) }, "Finish"), true);
  } else if (st.stage === "complete" || st.stage === "declined") {
    show(h);
    if (st.text) show(el("p", { class: "text" }, st.text), true);
    if (st.completion_code) {
      show(el("p", {}, "Your completion code:"), true);
      show(el("p", { class: "code", id: "code" }, st.completion_code), true);
    }
    if (st.redirect_url) {
      show(el("p", {}, el("a", { href: st.redirect_url, id: "redirect" }, "Return to the study site")), true);
      setTimeout(() => location.assign(st.redirect_url), 5000);
    }
  }
}

function renderItem(st) {
  const it = st.item;
  const t0 = performance.now();
  let attempts = 1;
  const video = el("video", { id: "video", preload: "auto", playsinline: true, disablepictureinpicture: true, src: it.video });
  if (it.subtitles) video.append(el("track", { kind: "subtitles", src: it.subtitles, srclang: "en", label: "Subtitles", default: true }));
  let watched = 0;
  video.addEventListener("timeupdate", () => { if (!video.seeking) watched = Math.max(watched, video.currentTime); });
  video.addEventListener("seeking", () => {
    if (video.currentTime > watched + 0.3) { video.currentTime = watched; api("POST", P("/events"), { kind: "seek_blocked", position: st.position }); }
  });
  const play = el("button", { id: "play", onclick: () => { video.play(); play.disabled = true; } }, "Play the video");
  const progress = el("p", { class: "muted", id: "progress" }, "Video " + (st.position + 1) + " of " + st.total);
  const status = el("p", { id: "status" });
  const measures = el("div", { id: "measures", hidden: true });
  show(el("h1", {}, st.title));
  show(progress, true);
  show(video, true);
  show(status, true);
  show(play, true);
  show(measures, true);
  video.addEventListener("error", () => {
    const detail = video.error ? "code " + video.error.code + " " + (video.error.message || "") : "unknown";
    api("POST", P("/events"), { kind: "video_error", position: st.position, detail: detail.slice(0, 500) });
    status.replaceChildren(el("span", { class: "error" }, it.video_failed + " "));
    status.append(el("button", { id: "retry", onclick: () => { attempts++; api("POST", P("/events"), { kind: "video_retry", position: st.position }); video.load(); play.disabled = false; status.textContent = ""; } }, "Try again"));
    if (attempts >= 3) {
      status.append(el("button", { id: "skip", onclick: () => step("POST", "/items/" + st.position, { video: { status: "failed", error: detail.slice(0, 500), attempts } }) }, "Continue"));
    }
  });
  video.addEventListener("ended", () => {
    play.hidden = true;
    showMeasures(st, measures, { status: "ended", play_ms: Math.round(performance.now() - t0), attempts });
  });
}

function showMeasures(st, box, videoReport) {
  const it = st.item;
  const shownAt = performance.now();
  let firstMove = null;
  const slider = el("input", { type: "range", id: "ist", min: it.ist.min, max: it.ist.max, value: it.ist.start, step: 1 });
  const gsRows = it.godspeed.rows.map((row, i) => {
    const cells = [];
    for (let k = 1; k <= it.godspeed.points; k++) {
      cells.push(el("td", {}, el("input", { type: "radio", name: "gs" + i, value: k, "aria-label": row.left + " " + k, onchange: check })));
    }
    return el("tr", {}, el("td", { class: "l" }, row.left), ...cells, el("td", { class: "r" }, row.right));
  });
  const why = el("textarea", { id: "why", maxlength: it.why.max_chars, oninput: check });
  const submit = el("button", { id: "submit", disabled: true }, "Next");
  slider.addEventListener("input", () => { if (firstMove === null) firstMove = Math.round(performance.now() - shownAt); check(); });
  function marks() {
    return it.godspeed.rows.map((_, i) => { const c = box.querySelector("input[name=gs" + i + "]:checked"); return c ? Number(c.value) : null; });
  }
  function check() {
    submit.disabled = firstMove === null || marks().includes(null) || why.value.trim() === "";
  }
  submit.addEventListener("click", () => {
    submit.disabled = true;
    step("POST", "/items/" + st.position, {
      video: videoReport,
      ist: { handle: Number(slider.value), first_move_ms: firstMove },
      godspeed: marks(),
      why: why.value,
      measures_ms: Math.round(performance.now() - shownAt),
    });
  });
  box.replaceChildren(
    el("p", {}, it.ist.prompt),
    el("div", { class: "ist" }, el("div", { class: "left" }, it.ist.left), el("div", { class: "right" }, it.ist.right)),
    slider,
    el("p", {}, it.godspeed.prompt),
    el("table", { class: "gs" }, el("tbody", {}, ...gsRows)),
    el("p", {}, it.why.prompt),
    why,
    submit,
  );
  box.hidden = false;
}

boot();
