// langnav chat page: what the robot sees and where it is, beside the conversation.
// The camera is polled as small JPEGs (one at a time, a few a second, none while the tab is
// hidden) with the request's detected box drawn over it; the map is the robot's occupancy grid
// with its pose and heading, the target, the goal, the planned path, the path driven and the
// other robots. app.js hands over the robot shown (watch), requests.js every request event
// it gets, live or from the history (event).
"use strict";

const CameraMap = (() => {
  const CAMERA_PERIOD_MS = 300; // after each frame: at most ~3 frames a second
  const SCENE_PERIOD_MS = 500;
  const MAP_CHECK_MS = 10000; // the grid rarely changes: its version is checked now and then
  const RETRY_MS = 2000;
  const WIDTHS = [160, 320, 480, 640]; // few sizes: pages share the gateway's encodings
  const TRAIL_STEP_M = 0.05;
  const ROBOT_RADIUS_M = 0.22;
  const SVG = "http://www.w3.org/2000/svg";
  const TERMINAL_STAGES = new Set(["succeeded", "failed", "canceled"]);

  const ui = {
    root: document.getElementById("robot-view"),
    frame: document.getElementById("camera-frame"),
    image: document.getElementById("camera-image"),
    boxes: document.getElementById("camera-boxes"),
    cameraState: document.getElementById("camera-state"),
    map: document.getElementById("map"),
    mapState: document.getElementById("map-state"),
  };

  const st = {
    headers: () => ({}),
    robot: "",
    generation: 0, // bumped on every robot change: loops of the previous robot stop
    timers: [],
    source: null, // {width, height} of the robot's full frame
    imageUrl: null,
    mapInfo: null,
    mapUrl: null,
    scene: null,
    requests: new Map(), // robot -> its latest request, as its events tell it
    unit: 0.05, // metres per CSS pixel on the map as drawn: markers keep a readable size
    boxesDrawn: "", // what the camera's boxes show now
  };

  function svg(tag, attrs, parent) {
    const node = document.createElementNS(SVG, tag);
    for (const [name, value] of Object.entries(attrs || {})) node.setAttribute(name, String(value));
    if (parent) parent.append(node);
    return node;
  }

  function later(generation, fn, ms) {
    if (generation !== st.generation) return;
    st.timers.push(setTimeout(() => generation === st.generation && fn(generation), ms));
  }

  async function get(path) {
    return fetch(`/api/v1/robots/${encodeURIComponent(st.robot)}/${path}`, {
      headers: st.headers(),
      cache: "no-cache", // revalidated: an unchanged frame or map comes back as 304
    });
  }

  async function problem(response) {
    try {
      const body = await response.json();
      return body.error.message;
    } catch (err) {
      return `HTTP ${response.status}`;
    }
  }

  // ------------------------------------------------------------ camera

  function cameraWidth() {
    const wanted = ui.frame.clientWidth * (window.devicePixelRatio || 1);
    return WIDTHS.find((w) => w >= wanted) || WIDTHS[WIDTHS.length - 1];
  }

  async function pollCamera(generation) {
    if (document.hidden) return; // visibilitychange starts it again
    let wait = CAMERA_PERIOD_MS;
    try {
      const response = await get(`camera.jpg?width=${cameraWidth()}`);
      if (generation !== st.generation) return;
      if (response.ok) {
        const blob = await response.blob();
        if (generation !== st.generation) return;
        st.source = {
          width: Number(response.headers.get("X-Source-Width")) || 640,
          height: Number(response.headers.get("X-Source-Height")) || 480,
        };
        const url = URL.createObjectURL(blob);
        const previous = st.imageUrl;
        st.imageUrl = url;
        ui.image.src = url;
        if (previous) URL.revokeObjectURL(previous);
        const age = Number(response.headers.get("X-Frame-Age")) || 0;
        setCameraState(
          age > 2 ? `frame ${age.toFixed(0)} s old` : "live",
          age > 2 ? "stale" : "live",
        );
        ui.frame.classList.add("has-frame");
        drawBoxes();
      } else {
        ui.frame.classList.remove("has-frame");
        setCameraState(await problem(response), "off");
        wait = response.status === 401 ? RETRY_MS * 5 : RETRY_MS;
      }
    } catch (err) {
      setCameraState("cannot reach the gateway", "off");
      wait = RETRY_MS;
    }
    later(generation, pollCamera, wait);
  }

  function setCameraState(text, kind) {
    ui.cameraState.textContent = text;
    ui.cameraState.className = `view-state ${kind}`;
  }

  function drawBoxes() {
    const req = st.requests.get(st.robot);
    const moved = Boolean(req) && req.stage === "navigating";
    // Once the request has ended the frame it was asked on is long gone: no box.
    const shown = Boolean(req) && Boolean(req.detection) && !TERMINAL_STAGES.has(req.stage);
    // Drawn again only when something it shows changed, not on every frame.
    const drawn = JSON.stringify([
      shown && req.id,
      shown && req.detection,
      moved,
      st.source,
      ui.boxes.clientWidth,
    ]);
    if (drawn === st.boxesDrawn) return;
    st.boxesDrawn = drawn;
    ui.boxes.replaceChildren();
    if (!st.source || !shown) return;
    ui.boxes.setAttribute("viewBox", `0 0 ${st.source.width} ${st.source.height}`);
    // The box is where the object was in the frame the request was asked on: once the robot
    // moves it is drawn dashed, as what was seen then.
    const { bbox, label } = req.detection;
    const group = svg("g", { class: moved ? "camera-box seen" : "camera-box" }, ui.boxes);
    svg(
      "rect",
      {
        x: bbox.x_min,
        y: bbox.y_min,
        width: Math.max(1, bbox.x_max - bbox.x_min),
        height: Math.max(1, bbox.y_max - bbox.y_min),
        "vector-effect": "non-scaling-stroke",
      },
      group,
    );
    const text = moved ? `${label} (when asked)` : label;
    const scale = st.source.width / Math.max(ui.boxes.clientWidth, 1);
    const size = Math.min(13, ui.boxes.clientWidth / 18) * scale;
    const y = bbox.y_min > size * 1.6 ? bbox.y_min - size * 0.45 : bbox.y_max + size * 1.15;
    const tag = svg("text", { x: bbox.x_min, y, "font-size": size, class: "camera-label" }, group);
    tag.textContent = text;
    let box = tag.getBBox();
    const pad = size * 0.25;
    const overflow = box.x + box.width + pad - st.source.width;
    if (overflow > 0) {
      tag.setAttribute("x", Math.max(pad, bbox.x_min - overflow));
      box = tag.getBBox();
    }
    const back = svg("rect", {
      x: box.x - pad,
      y: box.y - pad * 0.5,
      width: box.width + 2 * pad,
      height: box.height + pad,
      rx: pad,
      class: "camera-label-back",
    });
    group.insertBefore(back, tag);
  }

  // ------------------------------------------------------------ map

  async function loadMap(generation) {
    let wait = MAP_CHECK_MS;
    try {
      const response = await get("map");
      if (generation !== st.generation) return;
      if (response.ok) {
        const info = await response.json();
        if (!st.mapInfo || st.mapInfo.version !== info.version) {
          const png = await fetch(info.image, { headers: st.headers(), cache: "no-cache" });
          if (!png.ok) throw new Error(await problem(png));
          const blob = await png.blob();
          if (generation !== st.generation) return;
          if (st.mapUrl) URL.revokeObjectURL(st.mapUrl);
          st.mapUrl = URL.createObjectURL(blob);
          st.mapInfo = info;
          drawMap();
        }
      } else {
        setMapState(await problem(response), "off");
        wait = RETRY_MS;
      }
    } catch (err) {
      setMapState("cannot reach the gateway", "off");
      wait = RETRY_MS;
    }
    later(generation, loadMap, wait);
  }

  async function pollScene(generation) {
    if (document.hidden) return;
    let wait = SCENE_PERIOD_MS;
    try {
      const response = await get("scene");
      if (generation !== st.generation) return;
      if (response.ok) {
        st.scene = await response.json();
        drawMap();
      } else {
        wait = RETRY_MS;
      }
    } catch (err) {
      wait = RETRY_MS;
    }
    later(generation, pollScene, wait);
  }

  function setMapState(text, kind) {
    ui.mapState.textContent = text;
    ui.mapState.className = `view-state ${kind}`;
  }

  // Map coordinates (x east, y north) to the SVG's (y down): y is negated.
  const pt = (x, y) => `${x.toFixed(3)},${(-y).toFixed(3)}`;

  function drawMap() {
    const info = st.mapInfo;
    if (!info) return;
    const width = info.width * info.resolution;
    const height = info.height * info.resolution;
    const o = info.origin;
    ui.map.replaceChildren();
    // Where the map has something, turned by the origin's yaw about its corner.
    const [x0, y0, x1, y1] = info.extent;
    const corners = [
      [x0, y0],
      [x1, y0],
      [x0, y1],
      [x1, y1],
    ].map(([dx, dy]) => [
      o.x + dx * Math.cos(o.yaw) - dy * Math.sin(o.yaw),
      o.y + dx * Math.sin(o.yaw) + dy * Math.cos(o.yaw),
    ]);
    const xs = corners.map((c) => c[0]);
    const ys = corners.map((c) => c[1]);
    const left = Math.min(...xs);
    const top = -Math.max(...ys);
    const spanX = Math.max(...xs) - left;
    const spanY = Math.max(...ys) - Math.min(...ys);
    ui.map.setAttribute("viewBox", `${left} ${top} ${spanX} ${spanY}`);
    // The panel takes the map's shape, within reason.
    ui.map.style.aspectRatio = String(Math.min(1.6, Math.max(0.75, spanX / Math.max(spanY, 1e-6))));
    const shown = ui.map.getBoundingClientRect();
    st.unit = Math.max(spanX / Math.max(shown.width, 1), spanY / Math.max(shown.height, 1));
    const turn = (-o.yaw * 180) / Math.PI;
    const grid = svg("g", { transform: `rotate(${turn} ${o.x} ${-o.y})` }, ui.map);
    svg(
      "image",
      {
        href: st.mapUrl,
        x: o.x,
        y: -(o.y + height),
        width,
        height,
        preserveAspectRatio: "none",
        class: "map-grid",
      },
      grid,
    );
    const scene = st.scene;
    const req = st.requests.get(st.robot);
    const sameFrame = (pose) => !pose.frame_id || pose.frame_id === info.frame_id;
    if (scene && scene.plan && req && req.stage === "navigating" && scene.plan.points.length > 1) {
      svg(
        "polyline",
        { points: scene.plan.points.map(([x, y]) => pt(x, y)).join(" "), class: "map-plan" },
        ui.map,
      );
    }
    if (req && req.trail.length > 1) {
      svg(
        "polyline",
        { points: req.trail.map(([x, y]) => pt(x, y)).join(" "), class: "map-trail" },
        ui.map,
      );
    }
    for (const object of (scene && scene.objects) || []) {
      const mark = svg(
        "g",
        { class: "map-object", transform: `translate(${pt(object.x, object.y)})` },
        ui.map,
      );
      const half = 4 * st.unit;
      svg("rect", { x: -half, y: -half, width: 2 * half, height: 2 * half, rx: half / 3 }, mark);
      label(mark, object.label, 2 * half);
    }
    if (req && req.target) {
      const mark = svg(
        "g",
        { class: "map-target", transform: `translate(${pt(req.target.x, req.target.y)})` },
        ui.map,
      );
      const r = Math.max(0.12, 6 * st.unit);
      svg("circle", { r, "vector-effect": "non-scaling-stroke" }, mark);
      svg(
        "path",
        { d: `M ${-r} 0 H ${r} M 0 ${-r} V ${r}`, "vector-effect": "non-scaling-stroke" },
        mark,
      );
      if (req.label) label(mark, req.label, 1.5 * r);
    }
    if (req && req.goal) {
      const g = req.goal;
      const yaw = typeof g.yaw === "number" ? g.yaw : 0;
      const mark = svg(
        "g",
        {
          class: "map-goal",
          transform: `translate(${pt(g.position.x, g.position.y)}) rotate(${(-yaw * 180) / Math.PI})`,
        },
        ui.map,
      );
      const r = Math.max(ROBOT_RADIUS_M, 7 * st.unit);
      svg("circle", { r, "vector-effect": "non-scaling-stroke" }, mark);
      if (typeof g.yaw === "number") {
        svg("path", { d: `M 0 0 L ${1.6 * r} 0`, "vector-effect": "non-scaling-stroke" }, mark);
      }
    }
    for (const other of (scene && scene.others) || []) {
      if (sameFrame(other.pose)) drawRobot(other.pose, "map-other", other.robot);
    }
    if (scene && scene.pose && sameFrame(scene.pose)) drawRobot(scene.pose, "map-robot", null);
    if (scene && scene.pose) setMapState("", "off");
    else setMapState("where the robot is: unknown", "stale");
  }

  function drawRobot(pose, className, name) {
    const mark = svg(
      "g",
      {
        class: className,
        transform: `translate(${pt(pose.x, pose.y)}) rotate(${(-pose.yaw * 180) / Math.PI})`,
      },
      ui.map,
    );
    const r = Math.max(ROBOT_RADIUS_M, 7 * st.unit);
    svg("circle", { r, "vector-effect": "non-scaling-stroke" }, mark);
    // The heading: a wedge pointing along the robot's +x.
    const f = r / 0.22;
    svg(
      "path",
      {
        d: `M ${0.2 * f} 0 L ${-0.1 * f} ${0.13 * f} L ${-0.03 * f} 0 L ${-0.1 * f} ${-0.13 * f} Z`,
      },
      mark,
    );
    if (name) label(mark, name, 1.4 * r, (pose.yaw * 180) / Math.PI);
  }

  function label(parent, text, dy, unturn = 0) {
    const node = svg(
      "text",
      { y: -dy, "font-size": 11 * st.unit, transform: `rotate(${unturn})` },
      parent,
    );
    node.textContent = text;
  }

  // ------------------------------------------------------------ requests

  function event(ev) {
    if (!ev || !ev.robot) return;
    let req = st.requests.get(ev.robot);
    if (!req || req.id !== ev.request_id) {
      // The robot's latest request is the one with the latest event (a history comes too).
      if (req && ev.stamp < req.stamp) return;
      req = {
        id: ev.request_id,
        seq: -1,
        stamp: 0,
        stage: ev.stage,
        detection: null,
        label: null,
        target: null,
        goal: null,
        trail: [],
      };
      st.requests.set(ev.robot, req);
    }
    if (ev.seq <= req.seq) return;
    req.seq = ev.seq;
    req.stamp = ev.stamp;
    req.stage = ev.stage;
    if (ev.detection) {
      req.detection = ev.detection;
      req.label = ev.detection.label;
    }
    if (ev.goal) {
      req.target = ev.goal.target;
      req.goal = { position: ev.goal.goal.position, yaw: ev.goal.goal.yaw };
    }
    const pose = (ev.progress && ev.progress.current_pose) || (ev.result && ev.result.final_pose);
    if (pose) {
      const last = req.trail[req.trail.length - 1];
      if (!last || Math.hypot(pose.x - last[0], pose.y - last[1]) >= TRAIL_STEP_M)
        req.trail.push([pose.x, pose.y]);
    }
    if (ev.robot !== st.robot) return;
    drawBoxes();
    drawMap();
  }

  // ------------------------------------------------------------ robot

  function watch(robot) {
    if (robot === st.robot) return;
    st.generation += 1;
    st.timers.forEach(clearTimeout);
    st.timers = [];
    st.robot = robot;
    st.source = null;
    st.mapInfo = null;
    st.scene = null;
    ui.image.removeAttribute("src");
    ui.frame.classList.remove("has-frame");
    ui.boxes.replaceChildren();
    st.boxesDrawn = "";
    ui.map.replaceChildren();
    ui.root.hidden = !robot;
    if (!robot) return;
    ui.root.dataset.robot = robot;
    setCameraState("connecting…", "off");
    setMapState("loading the map…", "off");
    start();
  }

  function start() {
    const generation = st.generation;
    pollCamera(generation);
    loadMap(generation);
    pollScene(generation);
  }

  document.addEventListener("visibilitychange", () => {
    if (document.hidden || !st.robot) return;
    // Coming back: stop whatever waits and poll at once.
    st.generation += 1;
    st.timers.forEach(clearTimeout);
    st.timers = [];
    start();
  });

  window.addEventListener("resize", () => drawBoxes());

  return {
    init(headers) {
      st.headers = headers;
    },
    watch,
    event,
  };
})();
