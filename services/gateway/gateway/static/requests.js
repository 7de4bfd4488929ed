// langnav chat page, the requests: one conversation per robot, following the robot, not the tab.
// Each robot's view loads the robot's history (REST), then keeps a chat socket of its own open
// that resumes the unfinished requests and follows every new one, whoever sent it; a card's
// Cancel goes through its own robot's socket, so it always stops its own robot's request.
// Every piece of text from the user or the server goes through textContent, never parsed as HTML.
"use strict";

const HISTORY_PAGE = 20;

const STAGE_LABELS = {
  accepted: "Accepted",
  capturing: "Looking",
  locating: "Locating",
  asking: "Asking",
  grounding: "Planning",
  navigating: "Navigating",
  succeeded: "Arrived",
  failed: "Failed",
  canceled: "Canceled",
};
const TERMINAL = new Set(["succeeded", "failed", "canceled"]);
let answerRefs = 1; // refs of the answers sent by a question's buttons (a… beside the page's r…)

function el(tag, className, text) {
  const node = document.createElement(tag);
  if (className) node.className = className;
  if (text !== undefined && text !== null) node.textContent = String(text);
  return node;
}

function errorText(error) {
  if (error && typeof error === "object" && typeof error.message === "string") {
    return error.message;
  }
  return "unknown error";
}

// ---------------------------------------------------------------- failures in plain words

// Nav2's error codes (shared/shared/ros/codes.py Nav2Error): what happened, and what to try.
const NAV2_WORDS = {
  104: ["The robot could not keep to its path.", "Try again, or pick a spot with more room."],
  105: [
    "The robot got stuck and could not free itself.",
    "Clear the way or choose a spot that is easier to reach.",
  ],
  106: ["The robot found no safe way to move.", "Clear the way around it, then try again."],
  107: ["The robot took too long to follow its path.", "Try again."],
  203: ["The robot does not know where it is on the map.", "Check its localization."],
  204: ["That spot is outside the robot's map.", "Ask for a place the robot has mapped."],
  205: ["The robot is boxed in.", "Move it into the open, then try again."],
  206: ["That spot is taken.", "Ask for a spot beside it."],
  207: ["Planning took too long.", "Try again, or a nearer spot."],
  208: ["No way leads there.", "Ask for a place the robot can reach."],
};

// The coordinator's error codes (shared/shared/messages/base.py ErrorCode).
const ERROR_WORDS = {
  no_frame: ["The robot's camera sends no picture.", "Check the camera, then try again."],
  tf_unavailable: ["The robot does not know where its camera points.", "Try again in a moment."],
  vlm_unavailable: ["The vision model is not running.", "Start it, then try again."],
  vlm_timeout: ["The vision model took too long.", "Try again in a moment."],
  vlm_bad_answer: ["The vision model gave an answer that made no sense.", "Try again."],
  target_not_found: [
    "The robot cannot see that.",
    "Turn the robot towards it, or describe it another way.",
  ],
  invalid_depth: ["The robot cannot tell how far away it is.", "Try from another spot."],
  grounding_failed: ["The robot could not place that on its map.", "Try again from closer."],
  // Not "the robot did not move": a goal Nav2 took and then ended, and one nothing on the robot's
  // side answered for (it may have reached Nav2 all the same), end with this code too.
  navigation_unavailable: [
    "The robot's navigation did not take the goal: the navigator or Nav2 is not answering.",
    "The robot is most likely not moving: watch it to be sure, and check that both run.",
  ],
  navigation_rejected: ["The robot refused to go there.", "Ask for another spot."],
  timeout: ["The robot took too long and was stopped.", "Try again, or a nearer spot."],
  stop_unconfirmed: [
    "The robot may still be moving: nothing confirmed that it stopped.",
    "Watch the robot, and stop it by hand if needed.",
  ],
  interrupted: ["A restart interrupted the request before the robot moved.", "Send it again."],
  busy: ["The robot is busy with another request.", "Wait for it, or cancel it first."],
  service_unavailable: ["A service the robot needs is not running.", "Try again in a moment."],
  internal: ["Something went wrong inside langnav.", "Try again; the logs say more."],
};

// "the goal is 0.18 m from the robot bot2, within the robot radius 0.22 m": who holds the spot.
function blockingRobot(text) {
  const match = /(?:from|inside) the robot ([A-Za-z0-9_-]+)/.exec(text || "");
  return match ? match[1] : null;
}

// Words and a hint for a failed request's terminal event.
function explainFailure(ev) {
  const code = ev.error && ev.error.code;
  const nav2 = ev.result && Number(ev.result.error_code);
  if (nav2 === 206) {
    const other = blockingRobot(ev.result.error_msg || ev.message);
    if (other && other !== ev.robot) {
      return {
        text: `${other} is already there: the spot is taken.`,
        hint: `Send another robot, or move ${other} first.`,
      };
    }
  }
  const words = (nav2 && NAV2_WORDS[nav2]) || ERROR_WORDS[code];
  if (words) return { text: words[0], hint: words[1] };
  return { text: ev.error ? errorText(ev.error) : ev.message, hint: "" };
}

// ---------------------------------------------------------------- one request on the page

class RequestCard {
  constructor(view, text, { ref = null, requestId = null, elsewhere = false } = {}) {
    this.view = view;
    this.ref = ref;
    this.requestId = requestId;
    this.lastSeq = -1;
    this.maxDistance = 0;
    this.lastStage = null;
    this.recoveries = 0;
    this.done = false;

    this.user = el("li", elsewhere ? "user elsewhere" : "user", text);
    if (elsewhere) this.user.title = "Sent from another client";
    this.root = el("li", "robot");
    this.root.dataset.robot = view.robot;
    this.reply = el("div", "reply");
    const row = el("div", "status-row");
    this.stage = el("span", "stage", "Sending");
    this.status = el("span", "status-text", "Waiting for the gateway…");
    const tag = el("span", "robot-tag", view.robot);
    this.cancel = el("button", "danger", "Cancel");
    this.cancel.type = "button";
    this.cancel.hidden = true;
    this.cancel.title = `Stop ${view.robot}`;
    this.cancel.addEventListener("click", () => this.requestCancel());
    const end = el("span", "row-end"); // on a narrow card: a line of its own, on the right
    end.append(tag, this.cancel);
    row.append(this.stage, this.status, end);
    this.progress = el("div", "progress");
    this.progress.hidden = true;
    this.bar = el("div");
    this.progress.append(this.bar);
    this.note = el("div", "note");
    this.note.setAttribute("role", "status");
    this.result = el("div", "result");
    this.hint = el("div", "hint");
    this.options = el("div", "options");
    this.options.hidden = true;
    this.details = el("details");
    this.details.append(el("summary", null, "Details"));
    this.steps = el("ol");
    this.details.append(this.steps);
    this.root.append(this.reply, row, this.progress, this.options, this.note, this.result);
    this.root.append(this.hint);
    this.root.append(this.details);
  }

  nodes() {
    return [this.user, this.root];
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

  setNote(text, kind) {
    this.note.textContent = text;
    this.note.className = text ? `note ${kind}` : "note";
  }

  event(ev) {
    CameraMap.event(ev); // view.js: the box on the camera, the goal and the path on the map
    // Each event once, in order: a resumed or followed request may send what the page has.
    if (this.done || ev.seq <= this.lastSeq) return;
    this.lastSeq = ev.seq;
    this.statusBefore = undefined; // this event says what is going on now
    if (!this.requestId) this.requestId = ev.request_id;
    if (!TERMINAL.has(ev.stage)) this.cancel.hidden = false;
    const stageBefore = this.lastStage;
    // Progress arrives several times a second: the details keep one line per stage change
    // and per notice (a recovery, a silence).
    if (ev.stage !== this.lastStage || !ev.progress || this.recovering(ev)) {
      this.steps.append(el("li", null, `${STAGE_LABELS[ev.stage] || ev.stage}: ${ev.message}`));
      this.lastStage = ev.stage;
    }
    if (ev.reply) this.reply.textContent = ev.reply;
    this.showQuestion(ev.stage === "asking" ? ev.question : null);
    if (TERMINAL.has(ev.stage)) {
      this.finish(ev);
      return;
    }
    let text = ev.message;
    if (ev.stage === "navigating" && ev.progress) {
      text = this.showProgress(ev);
    } else if (ev.stage === "navigating" && stageBefore === "navigating") {
      // A notice without progress while driving: the robot is silent, or the navigator gone.
      this.setNote(ev.message, "stalled");
      text = "";
    } else if (ev.detection) {
      text = `${ev.message} (${ev.detection.label})`;
    }
    this.setStage(ev.stage, text);
  }

  recovering(ev) {
    return Boolean(ev.progress) && Number(ev.progress.number_of_recoveries) > this.recoveries;
  }

  showProgress(ev) {
    const progress = ev.progress;
    const left = Number(progress.distance_remaining);
    if (this.recovering(ev)) {
      this.recoveries = Number(progress.number_of_recoveries);
      this.noteDistance = left;
      this.setNote(`Stuck: trying to free itself (recovery ${this.recoveries}).`, "recovering");
    } else if (this.note.classList.contains("stalled")) {
      this.setNote("", "");
    } else if (this.note.classList.contains("recovering") && left < this.noteDistance - 0.2) {
      this.setNote("", ""); // moving on again
    }
    this.maxDistance = Math.max(this.maxDistance, left);
    let text = `${left.toFixed(1)} m to go`;
    const eta = Number(progress.estimated_time_remaining_s);
    if (eta > 0) text += ` · about ${Math.ceil(eta)} s`;
    this.progress.hidden = false;
    const share = this.maxDistance > 0 ? 1 - left / this.maxDistance : 0;
    this.bar.style.width = `${Math.round(Math.min(1, Math.max(0, share)) * 100)}%`;
    return text;
  }

  // A question's options as buttons; each answers it as if its words were typed.
  showQuestion(question) {
    this.options.replaceChildren();
    this.options.hidden = !question;
    if (!question) return;
    for (const option of question.options) {
      const button = el("button", null, option.label);
      button.type = "button";
      button.addEventListener("click", () => {
        const answer = { answer_to: this.requestId, option: option.index };
        if (this.view.submit(option.label, `a${answerRefs++}`, answer)) {
          this.showQuestion(null);
        }
      });
      this.options.append(button);
    }
  }

  // The answer to a message that started no request ("stop", "where are you?").
  replied(frame) {
    this.done = true;
    this.cancel.hidden = true;
    this.stage.hidden = true;
    this.status.textContent = "";
    this.reply.textContent = frame.text;
  }

  finish(ev) {
    this.done = true;
    this.cancel.hidden = true;
    this.showQuestion(null);
    this.setNote("", "");
    // The outcome is said once, in the result; the status line stays empty.
    this.setStage(ev.stage, "");
    let text = ev.message;
    let hint = "";
    if (ev.stage === "succeeded") {
      this.bar.style.width = "100%";
      text = ev.arrival ? ev.arrival.reply : "Arrived.";
    } else if (ev.stage === "failed") {
      ({ text, hint } = explainFailure(ev));
    }
    // The coordinator's message of a cancel already names the outcome ("Canceled: …").
    this.result.textContent = text;
    this.result.className = `result ${ev.stage}`;
    this.hint.textContent = hint;
  }

  disconnected() {
    if (this.done) return;
    this.statusBefore ??= this.status.textContent;
    this.status.textContent = "Connection lost; reconnecting…";
  }

  // Followed again after a reconnect (or a reload): the last status stands until the next event.
  resumed() {
    if (this.statusBefore === undefined) return;
    if (!this.done) this.status.textContent = this.statusBefore;
    this.statusBefore = undefined;
  }

  fail(error) {
    this.done = true;
    this.cancel.hidden = true;
    this.setStage("failed", "");
    const words = ERROR_WORDS[error && error.code];
    this.result.textContent = words ? words[0] : errorText(error);
    this.result.className = "result failed";
    this.hint.textContent = words ? words[1] : "";
  }

  requestCancel() {
    if (!this.requestId || this.done) return;
    if (!this.view.send({ type: "cancel", request_id: this.requestId })) return;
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

// ---------------------------------------------------------------- one robot's conversation

class RobotView {
  // `page`: {main, apiKey(), authHeaders(), onConnection(view), onBusy(view, busy), onNeedKey()}
  // from app.js.
  constructor(robot, page) {
    this.robot = robot;
    this.page = page;
    this.list = el("ol", "conversation robot-log");
    this.list.dataset.robot = robot;
    this.list.setAttribute("aria-live", "polite");
    this.list.hidden = true;
    this.older = el("li", "older");
    this.olderButton = el("button", "ghost", "Show older requests");
    this.olderButton.type = "button";
    this.olderButton.addEventListener("click", () => this.loadHistory(this.nextBefore));
    this.older.append(this.olderButton);
    this.older.hidden = true;
    this.list.append(this.older);
    page.main.append(this.list);
    this.byRef = new Map(); // ref -> RequestCard awaiting "accepted"
    this.byId = new Map(); // request_id -> RequestCard
    this.nextBefore = null;
    this.socket = null;
    this.retryDelay = 500;
    this.retryTimer = null;
    this.closed = false;
    this.connection = { text: "connecting", kind: "off" };
  }

  async start() {
    await this.loadHistory(null);
    this.connect();
  }

  close() {
    this.closed = true;
    clearTimeout(this.retryTimer);
    if (this.socket) {
      this.socket.onclose = null;
      this.socket.close(1000);
    }
    this.list.remove();
  }

  show(visible) {
    this.list.hidden = !visible;
    if (visible) this.scrollDown();
  }

  get visible() {
    return !this.list.hidden;
  }

  scrollDown() {
    if (!this.visible) return;
    const main = this.page.main;
    main.scrollTop = main.scrollHeight;
  }

  notice(text, bad = false) {
    this.list.append(el("li", bad ? "notice bad" : "notice", text));
    this.scrollDown();
  }

  setConnection(text, kind) {
    this.connection = { text, kind };
    this.page.onConnection(this);
  }

  // ------------------------------------------------------------ history (REST)

  async loadHistory(before) {
    const query = new URLSearchParams({ limit: String(HISTORY_PAGE) });
    if (before !== null) query.set("before", String(before));
    const url = `/api/v1/robots/${encodeURIComponent(this.robot)}/requests?${query}`;
    let body = null;
    try {
      const response = await fetch(url, { headers: this.page.authHeaders() });
      body = await response.json();
      if (!response.ok) throw new Error(errorText(body && body.error));
    } catch (err) {
      this.notice(`Cannot load ${this.robot}'s earlier requests: ${err.message || err}`, true);
      return;
    }
    // Newest first: each goes on top of the ones after it, just below the "older" button.
    for (const record of body.records) {
      if (this.byId.has(record.request_id)) continue;
      const card = this.cardOf(record, false);
      this.older.after(...card.nodes());
    }
    this.nextBefore = body.next_before;
    this.older.hidden = body.next_before === null;
    if (before === null) this.scrollDown();
  }

  cardOf(record, elsewhere) {
    const card = new RequestCard(this, record.text, { requestId: record.request_id, elsewhere });
    this.byId.set(record.request_id, card);
    for (const ev of record.events) card.event(ev);
    return card;
  }

  // ------------------------------------------------------------ the robot's chat socket

  connect() {
    if (this.closed) return;
    clearTimeout(this.retryTimer);
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const path = `/api/v1/robots/${encodeURIComponent(this.robot)}/chat`;
    this.setConnection("connecting", "off");
    const socket = new WebSocket(`${scheme}://${location.host}${path}`);
    this.socket = socket;
    socket.onopen = () => {
      this.retryDelay = 500;
      const key = this.page.apiKey();
      if (key) {
        // Browsers cannot set headers on a websocket: the key is the first frame.
        socket.send(JSON.stringify({ type: "auth", api_key: key }));
      } else {
        this.ready();
      }
    };
    socket.onmessage = (message) => {
      let frame;
      try {
        frame = JSON.parse(message.data);
      } catch (err) {
        this.notice("The gateway sent something unreadable.", true);
        return;
      }
      if (frame.type === "authenticated") {
        this.ready();
        return;
      }
      this.onFrame(frame);
    };
    socket.onclose = (event) => this.lost(socket, event);
  }

  lost(socket, event) {
    if (this.socket !== socket) return;
    this.socket = null;
    for (const card of this.byRef.values()) {
      card.fail({ message: "The connection was lost before the gateway answered; send it again." });
    }
    this.byRef.clear();
    for (const card of this.byId.values()) card.disconnected();
    if (event.code === 4401) {
      this.setConnection("needs key", "bad");
      this.page.onNeedKey();
      return;
    }
    if (event.code === 4403) {
      this.setConnection("origin refused", "bad");
      return;
    }
    if (event.code === 4404 || event.code === 4422) {
      this.setConnection("unknown robot", "bad");
      return;
    }
    this.setConnection("reconnecting", "bad");
    this.retryTimer = setTimeout(() => this.connect(), this.retryDelay);
    this.retryDelay = Math.min(this.retryDelay * 2, 10000);
  }

  // The socket is open (and its key accepted): resume what the page has, follow the rest.
  ready() {
    this.setConnection(`connected to ${this.robot}`, "on");
    for (const [requestId, card] of this.byId) {
      if (!card.done) this.send({ type: "resume", request_id: requestId, seq: card.lastSeq });
    }
    this.send({ type: "follow" });
  }

  send(frame) {
    if (!this.socket || this.socket.readyState !== WebSocket.OPEN) {
      this.notice(`Not connected to ${this.robot} yet.`, true);
      return false;
    }
    this.socket.send(JSON.stringify(frame));
    return true;
  }

  // `answer`: {answer_to, option} of a question's button.
  submit(text, ref, answer = {}) {
    if (!this.send({ text, ref, ...answer })) return false;
    const card = new RequestCard(this, text, { ref });
    this.byRef.set(ref, card);
    this.list.append(...card.nodes());
    this.scrollDown();
    return true;
  }

  onFrame(frame) {
    this.handle(frame);
    const busy = [...this.byId.values()].some((card) => !card.done);
    if (busy !== this.busy) {
      this.busy = busy;
      this.page.onBusy(this, busy);
    }
  }

  handle(frame) {
    switch (frame.type) {
      case "accepted": {
        const card = this.byRef.get(frame.ref);
        if (!card) return;
        this.byRef.delete(frame.ref);
        this.byId.set(frame.request_id, card);
        card.accepted(frame.request_id);
        break;
      }
      case "followed": {
        // Another client's request (or one the page had from the history): shown here too.
        const record = frame.record;
        const card = this.byId.get(record.request_id);
        if (card) {
          for (const ev of record.events) card.event(ev);
        } else {
          this.list.append(...this.cardOf(record, true).nodes());
        }
        this.scrollDown();
        break;
      }
      case "reply": {
        const card = this.byRef.get(frame.ref);
        if (!card) return;
        this.byRef.delete(frame.ref);
        card.replied(frame);
        break;
      }
      case "event": {
        const card = this.byId.get(frame.event.request_id);
        if (card) {
          card.event(frame.event);
          this.scrollDown();
        }
        break;
      }
      case "resumed": {
        const card = this.byId.get(frame.request_id);
        if (card) card.resumed();
        break;
      }
      case "cancel_reply": {
        const card = this.byId.get(frame.reply.request_id);
        if (card) card.cancelReply(frame.reply);
        break;
      }
      case "error": {
        const card =
          (frame.ref && this.byRef.get(frame.ref)) ||
          (frame.request_id && this.byId.get(frame.request_id));
        if (card) {
          this.byRef.delete(frame.ref);
          card.fail(frame.error);
        } else {
          this.notice(errorText(frame.error), true);
        }
        break;
      }
      default:
        break;
    }
  }
}
