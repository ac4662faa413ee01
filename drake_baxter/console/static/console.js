// The operator's console page (docs/console.md): camera tiles, the Meshcat view, the arms' IR bars and
// force arrows, Baxter's own safety state (self-collision avoidance, contact safety: docs/safety.md), the
// run's status and the key map; keys go to the server over the websocket at once.
"use strict";
const stats = { frameAges: [], keyLatencies: [], keyCodes: [], frames: [0, 0, 0], refused: 0, lastRefusal: "" };
window.consoleStats = stats;
const HEADER_BYTES = 32;  // messages.FRAME_HEADER: "<4sB3xHHddI"
const MAX_FORCE_N = 5.0;  // the arrow's full length (the Omni's peak force is about 3.3 N)
const ws = new WebSocket(`ws://${location.host}/ws${location.search}`);  // the session's token
ws.binaryType = "arraybuffer";
window.consoleSocket = ws;
let hello = null;
const tiles = [], decoding = [], pending = [];

// The loopback names: Meshcat's page is put on the other one than this page's, so that it is another
// site and the browser runs it (its WebGL, drawn in software without a GPU) in another renderer
// process: on this page's main thread it held the keys' acks and the frames for seconds (docs/console.md).
const OTHER_LOOPBACK = { "127.0.0.1": "localhost", "localhost": "127.0.0.1" };

function crossSite(url) {
  const u = new URL(url);
  if (u.hostname === location.hostname && OTHER_LOOPBACK[u.hostname]) u.hostname = OTHER_LOOPBACK[u.hostname];
  return u.href;
}

function setup(message) {
  hello = message;
  // The two-process operator's model is its own Meshcat, posed from the link (model_note says what it
  // shows), or none with --no-console-model (docs/console.md): the view's place says so.
  if (message.meshcat_url) document.getElementById("model").src = crossSite(message.meshcat_url);
  else document.getElementById("model").srcdoc = "<p style='font:13px sans-serif'>3D model: off (the views are the robot's cameras)</p>";
  document.getElementById("model-note").textContent = message.model_note || "";
  const cameras = document.getElementById("cameras");
  message.cameras.forEach((camera, i) => {
    const tile = document.createElement("div");
    tile.className = "tile";
    tile.innerHTML = `<canvas width="${camera.width}" height="${camera.height}"></canvas><span class="label">${camera.name}</span>`;
    cameras.appendChild(tile);
    tiles.push(tile.querySelector("canvas"));
    decoding.push(false); pending.push(null);
  });
  const arms = document.getElementById("arms");
  for (const side of message.sides) {
    arms.insertAdjacentHTML("beforeend", `<div class="arm" id="arm-${side}"><div class="ir" title="IR range"><div></div></div>` +
      `<canvas width="90" height="90" title="force (top view)"></canvas><div><b>${side}</b><div class="text"></div><div class="safety"></div></div></div>`);
  }
  const keys = (k) => k.replace(/^Key|^Digit/, "");
  let text = "";
  for (const [half, map] of Object.entries(message.key_map)) {
    text += `${half}: ` + ["x", "y", "z", "roll", "pitch", "yaw"].map((a) => `${a} ${keys(map[a][0])}/${keys(map[a][1])}`).join(", ") +
      `; clutch ${keys(map.clutch)}, gripper ${keys(map.gripper)}, re-centre ${keys(map.recentre)}\n`;
  }
  // The two-process operator has neither (null): its run ends at its duration.
  text += "head pan ←/→" + (message.switch_key ? `, switch arm ${keys(message.switch_key)}` : "") +
    (message.stop_key ? `, stop ${message.stop_key === "Escape" ? "Esc" : message.stop_key}` : "");
  document.getElementById("keymap").textContent = text;
}

function drawFrame(index, header, blob) {
  decoding[index] = true;
  createImageBitmap(blob).then((bitmap) => {
    tiles[index].getContext("2d").drawImage(bitmap, 0, 0, tiles[index].width, tiles[index].height);
    bitmap.close();
    stats.frameAges.push(Date.now() - header.renderEpochMs);
    if (stats.frameAges.length > 5000) stats.frameAges.shift();
    stats.frames[index] = (stats.frames[index] || 0) + 1;
  }).finally(() => {
    decoding[index] = false;
    const next = pending[index];
    if (next) { pending[index] = null; drawFrame(index, next.header, next.blob); }
  });
}

function onFrame(buffer) {
  const view = new DataView(buffer);
  const index = view.getUint8(4);
  const header = { renderEpochMs: view.getFloat64(20, true), simT: view.getFloat64(12, true) };
  const blob = new Blob([new Uint8Array(buffer, HEADER_BYTES)], { type: "image/jpeg" });
  if (index >= tiles.length) return;
  if (decoding[index]) pending[index] = { header, blob };  // latest wins
  else drawFrame(index, header, blob);
}

function drawForce(canvas, f) {
  const g = canvas.getContext("2d"), c = canvas.width / 2;
  g.clearRect(0, 0, canvas.width, canvas.height);
  g.strokeStyle = "#666"; g.beginPath(); g.arc(c, c, c - 2, 0, 2 * Math.PI); g.stroke();
  if (!f) return;
  // Top view from behind the robot: world x (forward) up the screen, world y (left) to the left.
  const scale = (c - 6) / MAX_FORCE_N, dx = -f[1] * scale, dy = -f[0] * scale;
  g.strokeStyle = "#f80"; g.lineWidth = 3; g.beginPath(); g.moveTo(c, c); g.lineTo(c + dx, c + dy); g.stroke();
  g.fillStyle = "#f80"; g.beginPath(); g.arc(c + dx, c + dy, 3, 0, 2 * Math.PI); g.fill();
}

// One arm's safety state as the SDK's states name it: CollisionAvoidanceState (held, other_arm, the
// objects) with the closest checked distance once within the watched band, CollisionDetectionState.
function safetyText(side, safety) {
  // null: none came over the link (a ROS robot sends none), as the IR reading's NaN.
  if (safety === null) return 'safety state <span class="off">not on the link</span>';
  const on = hello.safety || {};
  let text = "avoidance ";
  if (!on.collision_avoidance) text += '<span class="off">off</span>';
  else if ((on.suppressed || []).includes(side)) text += '<span class="off">suppressed</span>';
  else if (safety.held) {
    const names = safety.collision_objects.join(", ");
    const by = safety.other_arm ? "the other arm" + (names ? ": " + names : "") : names;
    text += `<span class="warn">HELD</span>${by ? " by " + by : ""}`;
  } else text += '<span class="on">free</span>';
  // Always one line (the box keeps its height): the distance once within the watched band.
  const d = safety.min_distance_m;
  if (!on.collision_avoidance || d === null) text += "<br>closest -";
  else if (d < on.show_within_m) {
    text += `<br>closest <span class="${d < on.margin_m ? "warn" : ""}">${(1000 * d).toFixed(0)} mm</span> (margin ${(1000 * on.margin_m).toFixed(0)})`;
  } else text += `<br>closest over ${(1000 * on.show_within_m).toFixed(0)} mm`;
  text += "<br>contact safety ";
  if (!on.contact_safety) text += '<span class="off">off</span>';
  else if ((on.suppressed_contact || []).includes(side)) text += '<span class="off">suppressed</span>';
  else text += safety.impact ? '<span class="warn">IMPACT: stopped</span>' : '<span class="on">ok</span>';
  if (safety.impacts) text += `, ${safety.impacts} impact${safety.impacts > 1 ? "s" : ""}`;
  return text;
}

function onStatus(s) {
  for (const [side, arm] of Object.entries(s.arms)) {
    const box = document.getElementById(`arm-${side}`);
    if (!box) continue;
    const fraction = arm.ir_fraction || 0;
    const bar = box.querySelector(".ir div");
    bar.style.height = `${100 * fraction}%`;
    bar.style.background = `rgb(${Math.round(255 * fraction)}, ${Math.round(255 * (1 - fraction))}, 30)`;
    drawForce(box.querySelector("canvas"), arm.force_W);
    const norm = arm.force_W ? Math.hypot(...arm.force_W) : 0;
    // The wrist IR sensor's reading; null: no return (bar empty) or nearer than its minimum (bar full).
    const distance = arm.ir_fraction === null ? "not on the link" : arm.distance_m !== null ? `${(100 * arm.distance_m).toFixed(0)} cm` : fraction >= 1 ? "too close" : "none";
    box.querySelector(".text").innerHTML = `clutch <span class="${arm.clutch ? "on" : "off"}">${arm.clutch ? "ON" : "off"}</span><br>` +
      `gripper ${arm.gripper ? "shut" : "open"}<br>IR ${distance}<br>force ${norm.toFixed(2)} N`;
    const safety = safetyText(side, arm.safety), line = box.querySelector(".safety");
    if (line.dataset.shown !== safety) {  // the DOM is touched only when the state shown changes
      line.innerHTML = line.dataset.shown = safety;
      box.classList.toggle("held", Boolean(arm.safety && arm.safety.held));
      box.classList.toggle("impact", Boolean(arm.safety && arm.safety.impact));
    }
  }
  const median = (a) => { if (!a.length) return NaN; const b = [...a].sort((x, y) => x - y); return b[Math.floor(b.length / 2)]; };
  document.getElementById("run").innerHTML = `t ${s.sim_t.toFixed(1)} s, real-time rate ${s.realtime_rate.toFixed(2)}` +
    (s.behind ? ' <span class="warn">NOT KEEPING UP</span>' : "") +
    `<br>head pan ${s.head_pan_rad === null ? "-" : (s.head_pan_rad * 180 / Math.PI).toFixed(0)}°<br>frame age ${median(stats.frameAges.slice(-60)).toFixed(0)} ms, ` +
    `key ${median(stats.keyLatencies.slice(-20)).toFixed(0)} ms, refused ${s.rejected}`;
}

ws.onmessage = (event) => {
  if (event.data instanceof ArrayBuffer) { onFrame(event.data); return; }
  const message = JSON.parse(event.data);
  if (message.type === "hello") setup(message);
  else if (message.type === "status") { stats.lastStatus = message; onStatus(message); }
  else if (message.type === "ack") {
    stats.keyLatencies.push(performance.now() - message.t);
    stats.keyCodes.push(message.code);
  }
  else if (message.type === "refused") { stats.refused += 1; stats.lastRefusal = message.reason; }
};
ws.onclose = () => { document.getElementById("run").innerHTML = '<span class="warn">disconnected</span>'; };

document.addEventListener("keydown", (event) => {
  if (!hello || !hello.key_codes.includes(event.code)) return;
  event.preventDefault();
  if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "key", code: event.code, t: performance.now() }));
});
