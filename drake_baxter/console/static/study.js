// The study's participant page (docs/study.md): the screen the study's runner sets (form, training,
// ready, task, score, survey, done) above the console page itself; messages in console/study_pages.py.
"use strict";
const stats = { screens: [], refused: 0, reasons: [], accepted: [] };
window.studyStats = stats;
const ws = new WebSocket(`ws://${location.host}/study/ws${location.search}`);  // the session's token
window.studySocket = ws;
const frame = document.getElementById("console");
frame.src = `/${location.search}`;
const box = document.getElementById("screen"), notice = document.getElementById("notice");
const START_KEY = "Enter", RESET_KEY = "Backspace";
let screen = { screen: "wait" }, clockTimer = null;

const send = (message) => { if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message)); };
const escape = (text) => String(text).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
const say = (text) => { notice.textContent = text; };

// A whole number within [low, high] from an input, or null (the page's own check; the server checks again).
function whole(input, low, high) {
  const text = input.value.trim();
  if (!/^-?\d+$/.test(text)) return null;
  const value = Number(text);
  return value >= low && value <= high ? value : null;
}

const minutes = (shown) => `${Math.floor(shown / 60)}:${String(Math.floor(shown % 60)).padStart(2, "0")}`;

// The training's countdown: the page's wall clock (the training is wall minutes).
function startCountdown(seconds) {
  const started = performance.now();
  const tick = () => {
    const shown = Math.max(0, seconds - (performance.now() - started) / 1000);
    const clock = document.getElementById("clock");
    if (clock) clock.textContent = minutes(shown);
  };
  tick();
  clockTimer = setInterval(tick, 250);
}

// A task's clock: the runner's simulated time and what is left of the protocol's limit (the limit is simulated time).
function setTaskClock(elapsed, left) {
  const clock = document.getElementById("clock"), rest = document.getElementById("left");
  if (clock) clock.textContent = minutes(elapsed);
  if (rest) rest.textContent = minutes(left);
}

const focusConsole = () => { frame.focus(); if (frame.contentWindow) frame.contentWindow.focus(); };

const screens = {
  wait: (s) => `<h2>${escape(s.text || "please wait...")}</h2>`,
  form: (s) => `<h2>Before we start</h2>No names: this study stores only the id ${escape(s.participant)} and your experience.` +
    `<label><input type="radio" name="experience" value="experienced"> more than ${s.above_hours} hours with this system</label>` +
    `<label><input type="radio" name="experience" value="inexperienced"> less (you train ${s.training_minutes} minutes first)</label>` +
    `<label>hours with the system (optional) <input type="number" id="hours" min="0" step="any"></label>` +
    `<button id="submit">Continue</button>`,
  training: (s) => `<h2>Training: ${s.minutes} minutes on the ${escape(s.task)} scene</h2>` +
    `Try the keys and the cameras (the key map is in the console's panel). <button id="start">Start training (${START_KEY})</button>`,
  training_run: (s) => `<h2>Training</h2>time left <span id="clock"></span> (nothing is recorded; it ends by itself)`,
  ready: (s) => `<h2>Task ${s.index + 1} of ${s.count}: ${escape(s.task)}</h2>${escape(s.description || "")}<br>` +
    `Time limit ${minutes(s.limit_s)} (simulated). When you are ready: <button id="start">Start (${START_KEY})</button>. ` +
    `During the task, Escape or the button gives up; ${RESET_KEY} or the button restarts the scene (a failure).`,
  task: (s) => `<h2>Task ${s.index + 1} of ${s.count}: ${escape(s.task)}</h2>time <span id="clock"></span>, ` +
    `time left <span id="left"></span> (simulated), attempt ${s.attempt}` +
    (s.failures ? `, ${s.failures} failure(s) so far (${escape(s.why || "")}: the scene restarted)` : "") +
    ` <button id="reset">Reset the scene (${RESET_KEY})</button> <button id="giveup">Give up</button>`,
  score: (s) => `<h2>${escape(s.task)}: ${s.success ? "done" : "not done"}</h2>${escape(s.text)} ` +
    `<input type="number" id="value" min="${s.low}" max="${s.high}" step="1"> (${s.low} to ${s.high}) <button id="submit">Continue</button>`,
  survey: (s) => `<h2>Last: the survey (${s.questions[0] ? `${s.questions[0].low} to ${s.questions[0].high}` : ""})</h2>` +
    s.questions.map((q) => `<label>${escape(q.text)} <input type="number" data-name="${escape(q.name)}" min="${q.low}" max="${q.high}" step="1"></label>`).join("") +
    `<button id="submit">Finish</button>`,
  done: (s) => `<h2>Thank you: the study is done.</h2>${escape(s.text || "")}`,
};

function submitForm() {
  const chosen = box.querySelector("input[name=experience]:checked");
  if (!chosen) { say("choose your experience"); return; }
  const hoursText = document.getElementById("hours").value.trim();
  const hours = hoursText === "" ? null : Number(hoursText);
  if (hours !== null && !(hours >= 0)) { say("hours: a number of hours, 0 or more, or empty"); return; }
  send({ type: "form", experience: chosen.value, hours });
}

function submitScore() {
  const value = whole(document.getElementById("value"), screen.low, screen.high);
  if (value === null) { say(`a whole number from ${screen.low} to ${screen.high}`); return; }
  send({ type: "score", index: screen.index, value });
}

function submitSurvey() {
  const answers = {};
  for (const input of box.querySelectorAll("input[data-name]")) {
    const q = screen.questions.find((question) => question.name === input.dataset.name);
    const value = whole(input, q.low, q.high);
    if (value === null) { say(`"${q.text}": a whole number from ${q.low} to ${q.high}`); input.focus(); return; }
    answers[q.name] = value;
  }
  send({ type: "survey", answers });
}

function show(s) {
  screen = s;
  stats.screens.push(s.screen);
  if (clockTimer) { clearInterval(clockTimer); clockTimer = null; }
  box.innerHTML = (screens[s.screen] || screens.wait)(s);
  say("");
  const on = (id, f) => { const element = document.getElementById(id); if (element) element.onclick = f; };
  on("start", () => send({ type: "start" }));
  on("giveup", () => send({ type: "give_up" }));
  on("reset", () => send({ type: "reset" }));
  on("submit", { form: submitForm, score: submitScore, survey: submitSurvey }[s.screen]);
  if (s.screen === "task") { setTaskClock(s.elapsed_s, s.limit_s - s.elapsed_s); focusConsole(); }
  if (s.screen === "training_run") { startCountdown(s.seconds); focusConsole(); }
  if (s.screen === "ready" || s.screen === "training") window.focus();
}

function onKey(event) {
  if (event.code === START_KEY && (screen.screen === "ready" || screen.screen === "training")) {
    event.preventDefault(); send({ type: "start" });
  } else if (event.code === "Escape" && screen.screen === "task" && event.view === window) {
    send({ type: "give_up" });  // inside the console's frame, Escape is its Stop key: the study counts that too
  } else if (event.code === RESET_KEY && screen.screen === "task") {
    event.preventDefault(); send({ type: "reset" });
  }
}
document.addEventListener("keydown", onKey);
frame.addEventListener("load", () => frame.contentWindow.document.addEventListener("keydown", onKey));

ws.onmessage = (event) => {
  const message = JSON.parse(event.data);
  if (message.type === "screen") show(message);
  else if (message.type === "clock") { stats.clock = message; if (screen.screen === "task") setTaskClock(message.elapsed_s, message.left_s); }
  else if (message.type === "accepted") stats.accepted.push(message.what);
  else if (message.type === "refused") { stats.refused += 1; stats.reasons.push(message.reason); say(`refused: ${message.reason}`); }
};
ws.onclose = () => { box.innerHTML = "<h2>disconnected: the study stopped (the same command resumes it)</h2>"; };
