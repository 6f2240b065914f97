// A mentalist study as a jsPsych 8 experiment: consent, instructions, the items of one list in
// order, debrief, the completion code. The study (lists, layouts, texts) is window.MENTALIST_STUDY,
// written by `mentalist stimuli jspsych` into study.js. The list comes from ?list=ID, else from
// JATOS's batch session (least started first), else at random; the layout (IST side, Godspeed
// order and reversals, attention checks) is one of the set's precomputed seeds, drawn at random.
// Nothing shown names a condition; the media have opaque names. Every word on the screen is the
// list's language's (study.js: its page catalogue, web/locales/<code>.toml, and its instruments):
// this file holds none of its own.
"use strict";
(function () {
  const S = window.MENTALIST_STUDY;
  const params = new URLSearchParams(location.search);
  const onJatos = typeof window.jatos !== "undefined";
  const randomInt = (n) => crypto.getRandomValues(new Uint32Array(1))[0] % n;
  const randomHex = (bytes) => Array.from(crypto.getRandomValues(new Uint8Array(bytes)), (b) => b.toString(16).padStart(2, "0")).join("");
  const esc = (text) => String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
  // The language shown: the set's until a list is assigned, then the list's.
  let L = S.languages[S.language] || S.languages[Object.keys(S.languages)[0]];
  // A catalogue's text with its {name} fields filled in.
  const t = (key, vars) => String(L.ui[key]).replace(/\{(\w+)\}/g, (m, name) => (vars && name in vars ? String(vars[name]) : m));
  // The page's heading, focusable by script: each new page moves the focus to it.
  const page = (body) => '<main><h1 id="heading" tabindex="-1">' + esc(L.pages.title) + "</h1>" + body + "</main>";
  const button = (id) => (choice) => '<button class="jspsych-btn" id="' + id(choice) + '">' + esc(choice) + "</button>";
  const focusHeading = () => { const h = document.getElementById("heading"); if (h) h.focus(); };

  function useLanguage(lang) {
    L = S.languages[lang];
    document.documentElement.lang = lang;
    document.title = L.pages.title;
  }

  async function leastStarted() {
    // JATOS's batch session is shared by every run of the batch: count the lists started, take the
    // least started (ties: the first), retrying when another run changed the counts meanwhile.
    for (let attempt = 0; attempt < 8; attempt++) {
      const started = Object.assign({}, jatos.batchSession.get("mentalist_started") || {});
      let best = S.list_ids[0];
      for (const id of S.list_ids) if ((started[id] || 0) < (started[best] || 0)) best = id;
      started[best] = (started[best] || 0) + 1;
      try {
        await jatos.batchSession.set("mentalist_started", started);
        return best;
      } catch (e) {
        await new Promise((r) => setTimeout(r, 200 + randomInt(800)));
      }
    }
    return S.list_ids[randomInt(S.list_ids.length)];
  }

  async function assign() {
    const asked = params.get("list");
    if (asked !== null) return asked in S.lists ? [asked, "url"] : [null, "url"];
    if (onJatos && jatos.batchSession) return [await leastStarted(), "jatos_batch"];
    return [S.list_ids[randomInt(S.list_ids.length)], "random"];
  }

  function finalScreen(jsPsych, text, code, url) {
    const display = jsPsych.getDisplayElement();
    let body = text ? '<p class="text">' + esc(text) + "</p>" : "";
    if (code) {
      body += '<p id="code-label">' + esc(t("code")) + '</p><p class="code" id="code" aria-labelledby="code-label code">'
        + esc(code) + "</p>";
    }
    if (!onJatos) body += '<p><button class="jspsych-btn" id="download">' + esc(t("download")) + "</button></p>";
    if (url) body += '<p><a id="redirect" href="' + esc(url) + '">' + esc(t("return")) + "</a></p>";
    display.innerHTML = page(body);
    focusHeading();
    const data = jsPsych.data.get();
    const participant = data.values()[0].participant;
    if (!onJatos) {
      display.querySelector("#download").addEventListener("click", () => data.localSave("json", "mentalist-" + participant + ".json"));
      return;
    }
    jatos.submitResultData(data.json()).then(() => {
      if (url) setTimeout(() => jatos.endStudyAndRedirect(url), 5000);
      else jatos.endStudy();
    });
  }

  async function run() {
    const [listId, assignedBy] = await assign();
    if (listId === null) {
      // a link with a list the set does not have: say so, in the set's language, and stop (once there is a body:
      // the scripts run in the head)
      if (document.readyState === "loading") await new Promise((r) => document.addEventListener("DOMContentLoaded", r));
      useLanguage(S.language in S.languages ? S.language : Object.keys(S.languages)[0]);
      document.body.innerHTML = page('<p class="error" role="alert">' + esc(t("no_list")) + "</p>");
      focusHeading();
      return;
    }
    useLanguage(S.list_languages[listId]);
    const items = S.lists[listId];
    const layouts = L.layouts[String(items.length)];
    const layout = layouts[randomInt(layouts.length)];
    const done = S.completion;
    const code = done.code || randomHex(4).toUpperCase();
    let declined = false;
    let comments = "";
    const jsPsych = initJsPsych({
      on_finish: () => {
        if (declined) {
          const url = done.screened_out_url ? done.screened_out_url.replace("{code}", done.screened_out_code || "") : null;
          finalScreen(jsPsych, L.pages.declined, done.screened_out_code, url);
        } else {
          finalScreen(jsPsych, null, code, done.url ? done.url.replace("{code}", code) : null);
        }
      },
    });
    const ids = {};
    for (const k of ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]) ids[k] = params.get(k);
    jsPsych.data.addProperties({
      participant: randomHex(16),
      list_id: listId,
      language: S.list_languages[listId],
      seed: layout.seed,
      attention: layout.attention,
      assigned_by: assignedBy,
      set_sha256: S.set_sha256,
      instruments_sha256: L.instruments_sha256,
      started_at: new Date().toISOString(),
      ...ids,
      jatos_study_result_id: onJatos ? jatos.studyResultId : null,
    });
    const timeline = [];
    timeline.push({
      type: jsPsychHtmlButtonResponse,
      stimulus: page('<p class="text">' + esc(L.pages.consent) + "</p>"),
      choices: [L.pages.consent_agree, t("decline")],
      button_html: (choice, i) => button(() => (i === 0 ? "agree" : "decline"))(choice),
      data: { mentalist: "consent" },
      on_load: focusHeading,
      on_finish: (data) => {
        data.agree = data.response === 0;
        declined = !data.agree;
      },
    });
    // Everything after consent, skipped as a whole by a participant who declines.
    const study = [];
    timeline.push({ timeline: study, conditional_function: () => !declined });
    study.push({
      type: jsPsychHtmlButtonResponse,
      stimulus: page('<p class="text">' + esc(L.pages.instructions) + "</p>"),
      choices: [t("continue")],
      button_html: button(() => "continue"),
      data: { mentalist: "instructions" },
      on_load: focusHeading,
    });
    items.forEach((it, index) => {
      const shown = layout.items[index];
      const left = shown.side === "mentalistic_left";
      study.push({
        type: jsPsychMentalistItem,
        item: it,
        layout: Object.assign({}, shown, {
          ist_left: left ? it.ist_mentalistic : it.ist_mechanistic,
          ist_right: left ? it.ist_mechanistic : it.ist_mentalistic,
        }),
        ist: L.ist,
        godspeed: L.godspeed,
        why: L.why,
        title: L.pages.title,
        progress: t("progress", { n: index + 1, total: items.length }),
        video_failed: L.pages.video_failed,
        ui: L.ui,
        lang: S.list_languages[listId],
      });
    });
    // The debrief: its text, then the comments (labelled) and the button that ends the study.
    study.push({
      type: jsPsychHtmlButtonResponse,
      stimulus: page('<p class="text" id="debrief-text">' + esc(L.pages.debrief) + '</p><label for="comments">'
        + esc(t("comments")) + '</label><textarea id="comments" name="comments" maxlength="5000"></textarea>'),
      choices: [t("finish")],
      button_html: button(() => "finish"),
      data: { mentalist: "debrief" },
      on_load: () => {
        document.getElementById("comments").addEventListener("input", (e) => { comments = e.target.value; });
        focusHeading();
      },
      on_finish: (data) => {
        data.comments = comments;
        data.completion_code = code;
        data.finished_at = new Date().toISOString();
      },
    });
    await jsPsych.run(timeline);
  }

  if (onJatos) jatos.onLoad(run);
  else run();
})();
