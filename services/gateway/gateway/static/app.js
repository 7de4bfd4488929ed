// langnav chat page: pick a robot, send requests over its chat websocket, follow each request.
// Every piece of text from the user or the server goes through textContent, never parsed as HTML.
// The API key never goes into a URL: a header for REST, the socket's first frame for the chat.
// After a lost connection the page resumes each unfinished request from its last seq.
"use strict";

const KEY_STORAGE = "langnav.apiKey";
const ROBOT_STORAGE = "langnav.robot";

const STAGE_LABELS = {
  accepted: "Accepted",
  capturing: "Looking",
  locating: "Locating",
  grounding: "Planning",
  navigating: "Navigating",
  succeeded: "Arrived",
  failed: "Failed",
  canceled: "Canceled",
};
const TERMINAL = new Set(["succeeded", "failed", "canceled"]);

const ui = {
  robot: document.getElementById("robot"),
  refresh: document.getElementById("refresh"),
  connection: document.getElementById("connection"),
  keyForm: document.getElementById("key-form"),
  keyInput: document.getElementById("api-key"),
  conversation: document.getElementById("conversation"),
  form: document.getElementById("chat-form"),
  text: document.getElementById("text"),
  send: document.getElementById("send"),
};

const state = {
  apiKey: sessionStorage.getItem(KEY_STORAGE) || "",
  socket: null,
  robot: "",
  retryDelay: 500,
  retryTimer: null,
  nextRef: 1,
  byRef: new Map(), // ref -> RequestCard awaiting "accepted"
  byId: new Map(), // request_id -> RequestCard
};

function el(tag, className, text) {
  const node = document.createElement(tag);
  if (className) node.className = className;
  if (text !== undefined && text !== null) node.textContent = String(text);
  return node;
}

function scrollDown() {
  const main = ui.conversation.parentElement;
  main.scrollTop = main.scrollHeight;
}

function notice(text, bad = false) {
  ui.conversation.append(el("li", bad ? "notice bad" : "notice", text));
  scrollDown();
}

function setConnection(text, kind) {
  ui.connection.textContent = text;
  ui.connection.className = `pill pill-${kind}`;
  ui.send.disabled = kind !== "on";
}

function errorText(error) {
  if (error && typeof error === "object" && typeof error.message === "string") {
    return error.message;
  }
  return "unknown error";
}

// ---------------------------------------------------------------- one request on the page

class RequestCard {
  constructor(text, ref) {
    this.ref = ref;
    this.requestId = null;
    this.lastSeq = -1;
    this.maxDistance = 0;
    this.lastStage = null;
    this.done = false;

    ui.conversation.append(el("li", "user", text));
    this.root = el("li", "robot");
    this.reply = el("div", "reply");
    const row = el("div", "status-row");
    this.stage = el("span", "stage", "Sending");
    this.status = el("span", "status-text", "Waiting for the gateway…");
    this.cancel = el("button", "danger", "Cancel");
    this.cancel.type = "button";
    this.cancel.hidden = true;
    this.cancel.addEventListener("click", () => this.requestCancel());
    row.append(this.stage, this.status, this.cancel);
    this.progress = el("div", "progress");
    this.progress.hidden = true;
    this.bar = el("div");
    this.progress.append(this.bar);
    this.result = el("div", "result");
    this.details = el("details");
    this.details.append(el("summary", null, "Details"));
    this.steps = el("ol");
    this.details.append(this.steps);
    this.root.append(this.reply, row, this.progress, this.result, this.details);
    ui.conversation.append(this.root);
    scrollDown();
  }

  accepted(requestId) {
    this.requestId = requestId;
    this.setStage("accepted", "Request accepted.");
    this.cancel.hidden = false;
  }

  setStage(stage, text) {
    this.stage.textContent = STAGE_LABELS[stage] || stage;
    this.stage.className = `stage ${stage}`;
    this.status.textContent = text;
  }

  event(ev) {
    // Each event once, in order: a resumed request may send what the page already has.
    if (this.done || ev.seq <= this.lastSeq) return;
    this.lastSeq = ev.seq;
    // Progress arrives several times a second: the details keep one line per stage change.
    if (ev.stage !== this.lastStage || !ev.progress) {
      this.steps.append(el("li", null, `${STAGE_LABELS[ev.stage] || ev.stage}: ${ev.message}`));
      this.lastStage = ev.stage;
    }
    if (ev.reply) this.reply.textContent = ev.reply;
    let text = ev.message;
    if (ev.stage === "navigating" && ev.progress) {
      const left = Number(ev.progress.distance_remaining);
      this.maxDistance = Math.max(this.maxDistance, left);
      text = `${left.toFixed(1)} m to go`;
      const eta = Number(ev.progress.estimated_time_remaining_s);
      if (eta > 0) text += ` · about ${Math.ceil(eta)} s`;
      this.progress.hidden = false;
      const share = this.maxDistance > 0 ? 1 - left / this.maxDistance : 0;
      this.bar.style.width = `${Math.round(Math.min(1, Math.max(0, share)) * 100)}%`;
    } else if (ev.detection) {
      text = `${ev.message} (${ev.detection.label})`;
    }
    this.setStage(ev.stage, text);
    if (TERMINAL.has(ev.stage)) this.finish(ev);
    scrollDown();
  }

  finish(ev) {
    this.done = true;
    this.cancel.hidden = true;
    let text = STAGE_LABELS[ev.stage];
    if (ev.stage === "succeeded") {
      this.bar.style.width = "100%";
      text = "Arrived.";
    } else if (ev.error) {
      text = `${text}: ${errorText(ev.error)}`;
    } else {
      // The coordinator's message already names the outcome ("Canceled: …").
      text = ev.message;
    }
    this.result.textContent = text;
    this.result.className = `result ${ev.stage}`;
  }

  resumed() {
    if (!this.done) this.status.textContent = "Reconnected; following the request again…";
  }

  fail(error) {
    this.done = true;
    this.cancel.hidden = true;
    this.setStage("failed", "");
    this.result.textContent = errorText(error);
    this.result.className = "result failed";
  }

  requestCancel() {
    if (!this.requestId || this.done) return;
    if (!send({ type: "cancel", request_id: this.requestId })) return;
    this.cancel.disabled = true;
    this.status.textContent = "Canceling…";
  }

  cancelReply(reply) {
    if (!reply.accepted) {
      this.cancel.disabled = false;
      this.status.textContent = reply.message;
    }
  }
}

// ---------------------------------------------------------------- HTTP and websocket

function authHeaders() {
  return state.apiKey ? { Authorization: `Bearer ${state.apiKey}` } : {};
}

function askForKey() {
  ui.keyForm.hidden = false;
  ui.keyInput.focus();
  setConnection("needs key", "bad");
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
    const flags = [];
    if (!robot.frames_ok) flags.push("no camera");
    if (robot.active_request) flags.push("busy");
    const label = flags.length ? `${robot.robot} (${flags.join(", ")})` : robot.robot;
    const option = el("option", null, label);
    option.value = robot.robot;
    ui.robot.append(option);
  }
  if (!body.length) {
    ui.robot.append(el("option", null, "no robots"));
    setConnection("no robots", "off");
    return;
  }
  const saved = localStorage.getItem(ROBOT_STORAGE);
  const names = body.map((r) => r.robot);
  ui.robot.value = names.includes(saved) ? saved : names[0];
  ui.robot.disabled = false;
  connect(ui.robot.value);
}

function connect(robot) {
  clearTimeout(state.retryTimer);
  if (state.socket) {
    state.socket.onclose = null;
    state.socket.close(1000);
  }
  if (state.robot !== robot) {
    // Another robot's requests are not resumed on this socket.
    state.byRef.clear();
    state.byId.clear();
  }
  state.robot = robot;
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const url = `${scheme}://${location.host}/api/v1/robots/${encodeURIComponent(robot)}/chat`;
  setConnection("connecting", "off");
  const socket = new WebSocket(url);
  state.socket = socket;
  socket.onopen = () => {
    state.retryDelay = 500;
    if (state.apiKey) {
      // Browsers cannot set headers on a websocket: the key is the first frame.
      socket.send(JSON.stringify({ type: "auth", api_key: state.apiKey }));
    } else {
      ready(robot);
    }
  };
  socket.onmessage = (message) => {
    let frame;
    try {
      frame = JSON.parse(message.data);
    } catch (err) {
      notice("The gateway sent something unreadable.", true);
      return;
    }
    if (frame.type === "authenticated") {
      ready(robot);
      return;
    }
    onFrame(frame);
  };
  socket.onclose = (event) => {
    if (state.socket !== socket) return;
    state.socket = null;
    for (const card of state.byRef.values()) {
      card.fail({ message: "The connection was lost before the gateway answered; send it again." });
    }
    state.byRef.clear();
    for (const card of state.byId.values()) {
      if (!card.done) card.status.textContent = "Connection lost; reconnecting…";
    }
    if (event.code === 4401) {
      askForKey();
      return;
    }
    if (event.code === 4403) {
      setConnection("origin refused", "bad");
      return;
    }
    if (event.code === 4404 || event.code === 4422) {
      setConnection("unknown robot", "bad");
      return;
    }
    setConnection("reconnecting", "bad");
    state.retryTimer = setTimeout(() => connect(robot), state.retryDelay);
    state.retryDelay = Math.min(state.retryDelay * 2, 10000);
  };
}

// The socket is open (and its key accepted): resume what the page still follows.
function ready(robot) {
  setConnection(`connected to ${robot}`, "on");
  for (const [requestId, card] of state.byId) {
    if (!card.done) send({ type: "resume", request_id: requestId, seq: card.lastSeq });
  }
}

function send(frame) {
  if (!state.socket || state.socket.readyState !== WebSocket.OPEN) {
    notice("Not connected to the robot yet.", true);
    return false;
  }
  state.socket.send(JSON.stringify(frame));
  return true;
}

function onFrame(frame) {
  switch (frame.type) {
    case "accepted": {
      const card = state.byRef.get(frame.ref);
      if (!card) return;
      state.byRef.delete(frame.ref);
      state.byId.set(frame.request_id, card);
      card.accepted(frame.request_id);
      break;
    }
    case "event": {
      const card = state.byId.get(frame.event.request_id);
      if (card) card.event(frame.event);
      break;
    }
    case "resumed": {
      const card = state.byId.get(frame.request_id);
      if (card) card.resumed();
      break;
    }
    case "cancel_reply": {
      const card = state.byId.get(frame.reply.request_id);
      if (card) card.cancelReply(frame.reply);
      break;
    }
    case "error": {
      const card =
        (frame.ref && state.byRef.get(frame.ref)) ||
        (frame.request_id && state.byId.get(frame.request_id));
      if (card) {
        state.byRef.delete(frame.ref);
        card.fail(frame.error);
      } else {
        notice(errorText(frame.error), true);
      }
      break;
    }
    default:
      break;
  }
}

// ---------------------------------------------------------------- page events

ui.form.addEventListener("submit", (event) => {
  event.preventDefault();
  const text = ui.text.value.trim();
  if (!text) return;
  const ref = `r${state.nextRef++}`;
  if (!send({ text, ref })) return;
  document.getElementById("welcome")?.remove();
  state.byRef.set(ref, new RequestCard(text, ref));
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
  notice(`Now talking to ${ui.robot.value}.`);
  connect(ui.robot.value);
});

ui.refresh.addEventListener("click", () => loadRobots());

ui.keyForm.addEventListener("submit", (event) => {
  event.preventDefault();
  state.apiKey = ui.keyInput.value.trim();
  sessionStorage.setItem(KEY_STORAGE, state.apiKey);
  loadRobots();
});

loadRobots();
