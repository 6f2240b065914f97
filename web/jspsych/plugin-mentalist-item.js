// One item of a mentalist study as one jsPsych trial: the video (no controls, no seeking, played to
// the end, the subtitles as a <track>), then the measures (the IST slider, the Godspeed rows with any
// attention check among them, the why-question). It writes one record per item, with the fields of
// the export's codebook and the answer as the study server takes it (docs/study.md). Its words are
// the list's language's page catalogue (the ui parameter: web/locales/<code>.toml's [ui]); the
// controls are named and described for screen readers as on the study server's pages.
"use strict";
var jsPsychMentalistItem = (function (jspsych) {
  const T = jspsych.ParameterType;
  const info = {
    name: "mentalist-item",
    version: "1.0.0",
    parameters: {
      item: { type: T.OBJECT, default: undefined }, // list_id, position, index, task, condition, view, item, video, subtitles
      layout: { type: T.OBJECT, default: undefined }, // side, rows, ist_left, ist_right
      ist: { type: T.OBJECT, default: undefined }, // prompt, min, max, start
      godspeed: { type: T.OBJECT, default: undefined }, // prompt, points
      why: { type: T.OBJECT, default: undefined }, // prompt, max_chars
      title: { type: T.STRING, default: "" },
      progress: { type: T.STRING, default: "" },
      video_failed: { type: T.STRING, default: "" }, // the instruments' pages.video_failed
      ui: { type: T.OBJECT, default: undefined }, // the language's page catalogue
      lang: { type: T.STRING, default: "" }, // its code (the subtitles' srclang)
    },
    data: {
      position: { type: T.INT },
      video: { type: T.OBJECT },
      ist: { type: T.OBJECT },
      godspeed: { type: T.OBJECT },
      why: { type: T.STRING },
    },
  };

  function el(tag, attrs, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else if (v !== null && v !== undefined && v !== false) node.setAttribute(k, v === true ? "" : v);
    }
    for (const c of children) if (c !== null && c !== undefined) node.append(c);
    return node;
  }

  // A catalogue's text with its {name} fields filled in.
  function text(ui, key, vars) {
    return String(ui[key]).replace(/\{(\w+)\}/g, (m, name) => (vars && name in vars ? String(vars[name]) : m));
  }

  class MentalistItemPlugin {
    constructor(jsPsych) {
      this.jsPsych = jsPsych;
    }

    trial(display, trial) {
      const it = trial.item;
      const t = (key, vars) => text(trial.ui, key, vars);
      const shownAt = new Date().toISOString();
      const t0 = performance.now();
      const events = [];
      let attempts = 1;
      const finish = (answer) => {
        display.replaceChildren();
        this.jsPsych.finishTrial({
          mentalist: "item",
          list_id: it.list_id,
          position: it.position,
          index: it.index,
          task: it.task,
          condition: it.condition,
          view: it.view,
          item: it.item,
          layout: { side: trial.layout.side, rows: trial.layout.rows.map((r) => ({ id: r.id, reversed: !!r.reversed })),
                    ist_left: trial.layout.ist_left, ist_right: trial.layout.ist_right },
          video: answer.video,
          ist: answer.ist === undefined ? null : answer.ist,
          godspeed: answer.godspeed === undefined ? null : answer.godspeed,
          why: answer.why === undefined ? null : answer.why,
          rt_ms: answer.measures_ms === undefined ? null : answer.measures_ms,
          shown_at: shownAt,
          submitted_at: new Date().toISOString(),
          events,
        });
      };
      const video = el("video", { id: "video", preload: "auto", playsinline: true, disablepictureinpicture: true, src: it.video,
                                  "aria-label": t("video_label") });
      if (it.subtitles) video.append(el("track", { kind: "subtitles", src: it.subtitles, srclang: trial.lang, label: t("subtitles"), default: true }));
      let watched = 0;
      video.addEventListener("timeupdate", () => { if (!video.seeking) watched = Math.max(watched, video.currentTime); });
      video.addEventListener("seeking", () => {
        if (video.currentTime > watched + 0.3) { video.currentTime = watched; events.push({ kind: "seek_blocked", at: new Date().toISOString() }); }
      });
      const play = el("button", { id: "play", class: "jspsych-btn", onclick: () => { video.play(); play.disabled = true; } }, t("play"));
      const status = el("p", { id: "status", role: "status" });
      const measures = el("section", { id: "measures", hidden: true, "aria-labelledby": "measures-heading" });
      display.replaceChildren(el("main", {}, el("h1", { id: "heading", tabindex: "-1" }, trial.title),
                                  el("p", { class: "muted", id: "progress" }, trial.progress), video, status, play, measures));
      display.querySelector("#heading").focus();
      video.addEventListener("error", () => {
        const detail = (video.error ? "code " + video.error.code + " " + (video.error.message || "") : "unknown").slice(0, 500);
        events.push({ kind: "video_error", at: new Date().toISOString(), detail });
        status.replaceChildren(el("span", { class: "error" }, trial.video_failed + " "));
        status.append(el("button", { id: "retry", class: "jspsych-btn", onclick: () => {
          attempts++; events.push({ kind: "video_retry", at: new Date().toISOString() });
          video.load(); play.disabled = false; status.textContent = ""; play.focus();
        } }, t("retry")));
        if (attempts >= 3) {
          status.append(el("button", { id: "skip", class: "jspsych-btn",
                                       onclick: () => finish({ video: { status: "failed", error: detail, attempts } }) }, t("skip")));
        }
        document.getElementById("retry").focus();
      });
      video.addEventListener("ended", () => {
        play.hidden = true;
        this.measures(trial, measures, { status: "ended", play_ms: Math.round(performance.now() - t0), attempts }, finish);
      });
    }

    measures(trial, box, videoReport, finish) {
      const t = (key, vars) => text(trial.ui, key, vars);
      const shownAt = performance.now();
      const rows = trial.layout.rows;
      let firstMove = null;
      const { min, max } = trial.ist;
      const mid = (min + max) / 2;
      const sliderText = (v) => t("slider_value", { value: v, max }) + ", "
        + (v === mid ? t("slider_middle") : v < mid ? t("slider_left") : t("slider_right"));
      const slider = el("input", {
        type: "range", id: "ist", min, max, value: trial.ist.start, step: 1,
        "aria-labelledby": "ist-prompt", "aria-describedby": "ist-ends", "aria-valuetext": sliderText(trial.ist.start),
      });
      const points = trial.godspeed.points;
      const gsRows = rows.map((row, i) => {
        // One radio group per row: named by its two poles; each circle by its place and, at the ends, its pole.
        const name = row.right ? t("row_label", { left: row.left, right: row.right, points }) : row.left;
        const cells = [];
        for (let k = 1; k <= points; k++) {
          const word = k === 1 && row.right ? row.left : k === points && row.right ? row.right : null;
          const label = word ? t("point_pole", { k, points, word }) : t("point", { k, points });
          cells.push(el("td", { class: "c" }, el("input", { type: "radio", name: "gs" + i, value: k, "aria-label": label, onchange: check })));
        }
        return el("tr", { role: "radiogroup", "aria-label": name, class: row.right ? null : "one", style: "--points: " + points },
          el("td", { class: "l", "aria-hidden": "true" }, row.left), ...cells, el("td", { class: "r", "aria-hidden": "true" }, row.right));
      });
      const why = el("textarea", { id: "why", maxlength: trial.why.max_chars, oninput: check });
      const submit = el("button", { id: "submit", class: "jspsych-btn", disabled: true }, t("next"));
      slider.addEventListener("input", () => {
        if (firstMove === null) firstMove = Math.round(performance.now() - shownAt);
        slider.setAttribute("aria-valuetext", sliderText(Number(slider.value)));
        check();
      });
      function marks() {
        return rows.map((_, i) => { const c = box.querySelector("input[name=gs" + i + "]:checked"); return c ? Number(c.value) : null; });
      }
      function check() {
        submit.disabled = firstMove === null || marks().includes(null) || why.value.trim() === "";
      }
      submit.addEventListener("click", () => {
        submit.disabled = true;
        finish({
          video: videoReport,
          ist: { handle: Number(slider.value), first_move_ms: firstMove },
          godspeed: marks(),
          why: why.value,
          measures_ms: Math.round(performance.now() - shownAt),
        });
      });
      const [left, right] = [trial.layout.ist_left, trial.layout.ist_right];
      box.replaceChildren(
        el("h2", { id: "measures-heading", class: "sr-only", tabindex: "-1" }, t("measures")),
        el("p", { id: "ist-prompt" }, trial.ist.prompt),
        el("div", { class: "ist" }, el("div", { class: "left", id: "ist-left" }, left), el("div", { class: "right", id: "ist-right" }, right)),
        el("p", { id: "ist-ends", class: "sr-only" }, t("slider_ends", { left, right })),
        slider,
        el("p", { id: "gs-prompt" }, trial.godspeed.prompt),
        el("table", { class: "gs", role: "presentation" }, el("tbody", {}, ...gsRows)),
        el("label", { for: "why", id: "why-prompt" }, trial.why.prompt),
        why,
        submit,
      );
      box.hidden = false;
      box.querySelector("#measures-heading").focus();
    }
  }
  MentalistItemPlugin.info = info;
  return MentalistItemPlugin;
})(jsPsychModule);
