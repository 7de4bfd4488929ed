// langnav chat page: pick a robot, send it requests, see each robot's requests (requests.js).
// The API key never goes into a URL: a header for REST, the socket's first frame for the chat.
// Every robot picked keeps its own view and socket: its cards go on updating while another
// robot is shown, and their Cancel buttons stop their own robot.
"use strict";

const KEY_STORAGE = "langnav.apiKey";
const ROBOT_STORAGE = "langnav.robot";

const ui = {
  robot: document.getElementById("robot"),
  refresh: document.getElementById("refresh"),
  connection: document.getElementById("connection"),
  keyForm: document.getElementById("key-form"),
  keyInput: document.getElementById("api-key"),
  main: document.querySelector("main"),
  conversation: document.getElementById("conversation"),
  form: document.getElementById("chat-form"),
  text: document.getElementById("text"),
  send: document.getElementById("send"),
};

const state = {
  apiKey: sessionStorage.getItem(KEY_STORAGE) || "",
  robot: "",
  views: new Map(), // robot -> RobotView
  noCamera: new Set(), // robots whose status said "no camera frames" at the last listing
  nextRef: 1,
};

function notice(text, bad = false) {
  ui.conversation.append(el("li", bad ? "notice bad" : "notice", text));
}

function setConnection(text, kind) {
  ui.connection.textContent = text;
  ui.connection.className = `pill pill-${kind}`;
  ui.send.disabled = kind !== "on";
}

function robotLabel(robot, noCamera, busy) {
  const flags = [];
  if (noCamera) flags.push("no camera");
  if (busy) flags.push("busy");
  return flags.length ? `${robot} (${flags.join(", ")})` : robot;
}

function authHeaders() {
  return state.apiKey ? { Authorization: `Bearer ${state.apiKey}` } : {};
}

function askForKey() {
  ui.keyForm.hidden = false;
  ui.keyInput.focus();
  setConnection("needs key", "bad");
}

// What the robot views need of the page.
const page = {
  main: ui.main,
  apiKey: () => state.apiKey,
  authHeaders,
  onNeedKey: askForKey,
  onConnection(view) {
    if (view.robot === state.robot) setConnection(view.connection.text, view.connection.kind);
  },
  // The picker says "busy" while the robot's view follows a request not ended yet.
  onBusy(view, busy) {
    const option = [...ui.robot.options].find((o) => o.value === view.robot);
    if (option) option.textContent = robotLabel(view.robot, state.noCamera.has(view.robot), busy);
  },
};

function closeViews() {
  for (const view of state.views.values()) view.close();
  state.views.clear();
  state.robot = "";
}

// Show ``robot``'s conversation (made, with its history and socket, the first time).
function selectRobot(robot) {
  state.robot = robot;
  CameraMap.watch(robot); // view.js: its camera and map
  let view = state.views.get(robot);
  if (!view) {
    view = new RobotView(robot, page);
    state.views.set(robot, view);
    view.start();
  }
  for (const other of state.views.values()) other.show(other === view);
  page.onConnection(view);
}

async function loadRobots() {
  ui.robot.disabled = true;
  let response;
  try {
    response = await fetch("/api/v1/robots", { headers: authHeaders() });
  } catch (err) {
    setConnection("offline", "bad");
    notice(`Cannot reach the gateway: ${err}`, true);
    return;
  }
  if (response.status === 401) {
    askForKey();
    return;
  }
  let body = null;
  try {
    body = await response.json();
  } catch (err) {
    body = null;
  }
  if (!response.ok) {
    notice(`Cannot list robots: ${errorText(body && body.error)}`, true);
    setConnection("unavailable", "bad");
    return;
  }
  ui.keyForm.hidden = true;
  ui.robot.replaceChildren();
  for (const robot of body) {
    if (robot.frames_ok) state.noCamera.delete(robot.robot);
    else state.noCamera.add(robot.robot);
    const label = robotLabel(robot.robot, !robot.frames_ok, Boolean(robot.active_request));
    const option = el("option", null, label);
    option.value = robot.robot;
    ui.robot.append(option);
  }
  const names = body.map((r) => r.robot);
  for (const robot of [...state.views.keys()]) {
    if (!names.includes(robot)) {
      state.views.get(robot).close();
      state.views.delete(robot);
    }
  }
  if (!body.length) {
    ui.robot.append(el("option", null, "no robots"));
    setConnection("no robots", "off");
    return;
  }
  const saved = localStorage.getItem(ROBOT_STORAGE);
  ui.robot.value = names.includes(state.robot) ? state.robot : names.includes(saved) ? saved : names[0];
  ui.robot.disabled = false;
  selectRobot(ui.robot.value);
}

// ---------------------------------------------------------------- page events

ui.form.addEventListener("submit", (event) => {
  event.preventDefault();
  const text = ui.text.value.trim();
  const view = state.views.get(state.robot);
  if (!text || !view) return;
  if (!view.submit(text, `r${state.nextRef++}`)) return;
  document.getElementById("welcome")?.remove();
  ui.text.value = "";
  ui.text.style.height = "";
});

ui.text.addEventListener("keydown", (event) => {
  if (event.key === "Enter" && !event.shiftKey && !event.isComposing) {
    event.preventDefault();
    ui.form.requestSubmit();
  }
});

ui.text.addEventListener("input", () => {
  ui.text.style.height = "auto";
  ui.text.style.height = `${ui.text.scrollHeight}px`;
});

ui.robot.addEventListener("change", () => {
  localStorage.setItem(ROBOT_STORAGE, ui.robot.value);
  selectRobot(ui.robot.value);
});

ui.refresh.addEventListener("click", () => loadRobots());

ui.keyForm.addEventListener("submit", (event) => {
  event.preventDefault();
  state.apiKey = ui.keyInput.value.trim();
  sessionStorage.setItem(KEY_STORAGE, state.apiKey);
  closeViews(); // their sockets and history were asked for with the old key
  loadRobots();
});

CameraMap.init(authHeaders);
loadRobots();
