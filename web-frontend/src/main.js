// The operator's page: live view over the WebSocket, presses, the points table, scans, the
// 3-D view (the scan's cloud, the points coloured by their deviation, the plan's fits).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const token = new URLSearchParams(location.search).get("token");
const N_FACES = 7;

function api(path, options = {}) {
  const headers = { ...(options.headers || {}) };
  if (token) headers.Authorization = `Bearer ${token}`;
  return fetch(path, { ...options, headers }).then(async (r) => {
    const body = r.headers.get("content-type")?.includes("json") ? await r.json() : await r.text();
    if (!r.ok) throw new Error(body.detail ? JSON.stringify(body.detail) : String(body));
    return body;
  });
}

const $ = (id) => document.getElementById(id);
const fmt = (v, n = 3) => (v === null || v === undefined ? "" : Number(v).toFixed(n));
const fmtLimit = (v) => String(Number(Number(v).toPrecision(3))); // 0.02, 1e-6 as given

// A point's predicted std has two parts: the press's own (corner noise, tip calibration,
// flag model: what the operator's limit holds, what a retake changes) and the rig
// calibration's (one error shared by every point and the scan: shown once, apart).
let limitMm = null; // the limit a press's own std is held to (GET /api/state)
let rigKnown = true; // the rig file holds its calibration's covariance

// ------------------------------------------------------------------ live view
let version = -1;
const ACCEPTED = "rgb(0,200,0)";
const REJECTED = "rgb(230,0,0)";

// The faces found in one camera drawn over its image (display pixels, pixel-centre origin):
// the finder's O-X and O-Y, a dot on each corner, the face id ("?" after a rejected one's).
function drawFaces(side, faces) {
  const img = $(`live-${side}`);
  const canvas = $(`faces-${side}`);
  const w = img.naturalWidth;
  const h = img.naturalHeight;
  if (!w || !h) return;
  if (canvas.width !== w || canvas.height !== h) {
    canvas.width = w;
    canvas.height = h;
  }
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, w, h);
  const r = Math.max(1.5, Math.min(w, h) / 300);
  g.font = `bold ${Math.round(6 * r + 6)}px sans-serif`;
  for (const f of faces) {
    if (f.camera !== side) continue;
    const colour = f.accepted ? ACCEPTED : REJECTED;
    g.strokeStyle = colour;
    g.fillStyle = colour;
    const [o, x, y] = f.finder_px.map(([u, v]) => [u + 0.5, v + 0.5]);
    g.beginPath();
    g.moveTo(...x);
    g.lineTo(...o);
    g.lineTo(...y);
    g.stroke();
    for (const [u, v] of f.q_px) {
      g.beginPath();
      g.arc(u + 0.5, v + 0.5, r, 0, 2 * Math.PI);
      g.fill();
    }
    const label = [x[0] + 0.25 * (x[0] - o[0]), x[1] + 0.25 * (x[1] - o[1])];
    g.fillText(f.accepted ? `${f.face_id}` : `${f.face_id}?`, ...label);
  }
}

function showLive(msg) {
  for (const side of ["left", "right"]) {
    const img = $(`live-${side}`);
    img.onload = () => drawFaces(side, msg.faces);
    img.src = `data:image/jpeg;base64,${msg[side]}`;
  }
  $("live-left").dataset.seq = msg.seq;
  const rows = [];
  for (let f = 1; f <= N_FACES; f++) {
    const cell = (camera) => {
      const d = msg.faces.find((x) => x.face_id === f && x.camera === camera);
      if (!d) return `<td class="face-unseen">-</td>`;
      const cls = d.accepted ? "face-ok" : "face-rejected";
      const title = d.accepted ? `quality ${d.quality}` : d.reason;
      return `<td class="${cls}" title="${escapeHtml(title)}">${d.accepted ? "ok" : "rejected"}</td>`;
    };
    rows.push(`<tr data-face="${f}"><td>${f}</td>${cell("left")}${cell("right")}</tr>`);
  }
  $("faces").tBodies[0].innerHTML = rows.join("");
  const p = msg.pose;
  const pose = $("pose");
  pose.className = `pose pose-${p.status}`;
  pose.textContent =
    p.status === "ok"
      ? `pose ok: tip std ${fmt(p.std_press_mm)} mm${limitMm === null ? "" : ` (limit ${fmtLimit(limitMm)})`}, faces ${p.faces.join(",")}`
      : `${p.status}: ${p.reason}`;
  statusUpdate(msg);
}

function statusUpdate(msg) {
  $("rate").textContent = `live ${fmt(msg.rate_hz, 1)} Hz${msg.live_error ? ` (${msg.live_error})` : ""}`;
  showScan(msg.scan);
  if (msg.version !== version) {
    version = msg.version;
    refreshPoints();
  }
}

// ------------------------------------------------------------------ scans
let cloudShown = null; // the id of the scan whose cloud the 3-D view shows
let scanning = false; // a scan has the cameras: no press
let pressing = false; // a press is on its way
function showScan(job) {
  if (!job) return;
  const status = $("scan-status");
  const bar = $("scan-progress");
  const running = job.status === "running";
  $("scan").disabled = running;
  $("scan-cancel").hidden = !running;
  scanning = running;
  $("press").disabled = scanning || pressing;
  bar.hidden = !running;
  status.dataset.status = job.status;
  status.dataset.scan = job.id;
  status.className = job.status === "failed" ? "failed" : "";
  if (running) {
    bar.max = Math.max(1, job.total);
    bar.value = job.done;
    status.textContent = `scan ${job.id}: ${job.step} ${job.done}/${job.total}`;
  } else if (job.status === "done") {
    status.textContent = `scan ${job.id}: ${job.n_points} points (${fmt(job.seconds, 1)} s)`;
    if (cloudShown !== job.id) loadCloud(job.id);
  } else {
    status.textContent = `scan ${job.id}: ${job.status}${job.error ? `: ${job.error}` : ""}`;
  }
}

function loadScans() {
  api("/api/scans")
    .then((list) => {
      $("scan-panel").hidden = false;
      if (list.length) showScan(list[list.length - 1]);
      const done = list.filter((j) => j.status === "done");
      if (done.length && cloudShown === null) loadCloud(done[done.length - 1].id);
    })
    .catch(() => {
      $("scan-panel").hidden = true; // served without a projector
    });
}

$("scan").addEventListener("click", () => {
  $("scan").disabled = true;
  api("/api/scans", { method: "POST" })
    .then(showScan)
    .catch((e) => {
      $("scan").disabled = false;
      $("scan-status").textContent = `error: ${e.message}`;
    });
});

$("scan-cancel").addEventListener("click", () => {
  const id = $("scan-status").dataset.scan;
  api(`/api/scans/${id}/cancel`, { method: "POST" }).then(showScan).catch(showError);
});

function loadCloud(id) {
  cloudShown = id;
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  fetch(`/api/scans/${id}/cloud`, { headers })
    .then((r) => (r.ok ? r.arrayBuffer() : Promise.reject(new Error(r.statusText))))
    .then((buf) => drawCloud(new Float32Array(buf)))
    .catch(() => {
      cloudShown = null;
    });
}

let socket = null;
function connect() {
  const conn = $("conn");
  conn.dataset.state = "connecting";
  conn.textContent = "connecting";
  const url = new URL("/ws/live", location.href);
  url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
  if (token) url.searchParams.set("token", token);
  socket = new WebSocket(url);
  socket.onopen = () => {
    conn.dataset.state = "open";
    conn.textContent = "connected";
    version = -1;
    loadCalibration();
    loadScans();
  };
  socket.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "live") showLive(msg);
    else statusUpdate(msg);
  };
  socket.onclose = () => {
    conn.dataset.state = "closed";
    conn.textContent = "disconnected: reconnecting";
    setTimeout(connect, 1000);
  };
}

// ------------------------------------------------------------------ calibration
function loadCalibration() {
  api("/api/calibration").then((c) => {
    const warn = c.warnings.map((w) => `<div class="warning">${escapeHtml(w)}</div>`).join("");
    $("calibration").innerHTML =
      `rig ${escapeHtml(c.rig.path)} (${c.rig.modified_utc}, baseline ${fmt(c.rig.baseline_mm, 1)} mm)` +
      ` &middot; probe ${escapeHtml(c.probe.path)} (${c.probe.modified_utc}, faces ${c.probe.faces.join(",")},` +
      ` ${c.probe.method}, ${c.probe.tip} tip)${warn}`;
    rigKnown = c.rig.has_covariance;
    refreshRig();
  });
}

// The session's one figure for the rig calibration's part of every point's std.
function refreshRig() {
  api("/api/state").then((s) => {
    $("session").textContent = `session ${s.session}`;
    const redraw = limitMm !== s.max_tip_std_mm; // the std colours' scale
    limitMm = s.max_tip_std_mm;
    if (redraw) drawPoints(points);
    const el = $("rig-std");
    el.dataset.rigStd = s.rig_std_mm ?? "";
    if (!rigKnown) {
      el.textContent =
        "rig calibration: its uncertainty is unknown (the rig file holds no calibration covariance)" +
        " and left out of the stds";
    } else if (s.rig_std_mm === null) {
      el.textContent = "rig calibration: its part of the std shows with the first point";
    } else {
      el.textContent =
        `rig calibration: +- ${fmt(s.rig_std_mm)} mm, one error shared by every point and the scan` +
        ` (no retake lowers it); the points' std is the press's own (limit ${fmtLimit(limitMm)} mm)`;
    }
  });
}

$("check").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const body = { diameter_mm: Number($("check-d").value), n_points: Number($("check-n").value) };
  api("/api/check/sphere", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  })
    .then((r) => {
      const verdict = r.within_3_std ? "within 3 std" : "OUTSIDE 3 std: check the calibration";
      $("check-result").textContent =
        `diameter ${fmt(r.diameter_mm)} mm (error ${fmt(r.error_mm)} +- ${fmt(r.diameter_std_mm)}` +
        ` mm, form ${fmt(r.form_mm)} mm): ${verdict}`;
    })
    .catch((e) => {
      $("check-result").textContent = `error: ${e.message}`;
    });
});

// ------------------------------------------------------------------ presses
let audio = null;
function beep() {
  try {
    audio = audio || new AudioContext();
    const osc = audio.createOscillator();
    osc.frequency.value = 880;
    osc.connect(audio.destination);
    osc.start();
    osc.stop(audio.currentTime + 0.12);
  } catch (e) {
    // no sound where the browser allows none
  }
}

function showPress(r) {
  const el = $("press-result");
  el.className = `press-result ${r.status}`;
  if (r.status === "ok") {
    const [x, y, z] = r.p_mm;
    const rig = r.std_rig_mm > 0 ? `, rig calibration +- ${fmt(r.std_rig_mm)} mm` : "";
    el.textContent = `accepted: point ${r.point_id} (${fmt(x)}, ${fmt(y)}, ${fmt(z)}) mm +- ${fmt(r.std_press_mm)} mm${rig}`;
    beep();
  } else {
    el.textContent = `${r.status.toUpperCase()}: ${r.reason}; take it again`;
  }
}

$("press").addEventListener("click", () => {
  pressing = true;
  $("press").disabled = true;
  api("/api/press", { method: "POST" })
    .then((r) => {
      showPress(r);
      refreshPoints();
    })
    .catch((e) => showError(e))
    .finally(() => {
      pressing = false;
      $("press").disabled = scanning;
    });
});

$("undo").addEventListener("click", () => {
  api("/api/undo", { method: "POST" }).then(refreshPoints).catch(showError);
});

function showError(e) {
  const el = $("press-result");
  el.className = "press-result failed";
  el.textContent = `error: ${e.message}`;
}

// ------------------------------------------------------------------ points
let points = [];
function refreshPoints() {
  return api("/api/points").then((list) => {
    points = list;
    const rows = list.map((p) => {
      const cls = [p.deleted ? "deleted" : "", p.status !== "ok" ? "rejected" : ""].join(" ");
      const action = p.deleted ? "restore" : "delete";
      return (
        `<tr data-point-id="${p.id}" class="${cls}"><td>${p.id}</td>` +
        `<td>${fmt(p.p_mm[0])}</td><td>${fmt(p.p_mm[1])}</td><td>${fmt(p.p_mm[2])}</td>` +
        `<td class="std" title="${escapeHtml(stdNote(p))}">${fmt(p.std_press_mm)}</td>` +
        `<td>${escapeHtml(p.status)}</td><td>${p.faces.join(",")}</td>` +
        `<td class="dev" title="${escapeHtml(deviationNote(p))}">${fmt(deviationOf(p))}</td>` +
        `<td><button type="button" data-action="${action}" data-id="${p.id}">${action}</button></td></tr>`
      );
    });
    $("points").tBodies[0].innerHTML = rows.join("");
    drawPoints(list);
    refreshPlan();
    refreshRig();
  });
}

function stdNote(p) {
  if (p.std_press_mm === null || p.std_press_mm === undefined) {
    return p.std_mm === null || p.std_mm === undefined
      ? "no std journalled"
      : `total ${fmt(p.std_mm)} mm: the journal does not part the rig's share`;
  }
  return `the press's own; with the rig calibration's ${fmt(p.std_rig_mm)} mm: ${fmt(p.std_mm)} mm`;
}

// ------------------------------------------------------------------ deviations
let fitResidual = new Map(); // point id -> its residual to its plan feature's fit, mm
function colourMode() {
  const m = $("colour-by").value;
  if (m !== "auto") return m;
  if (points.some((p) => p.dev_scan_mm !== null && p.dev_scan_mm !== undefined)) return "scan";
  return fitResidual.size ? "fit" : "std";
}

function deviationOf(p, mode = colourMode()) {
  if (mode === "scan") return p.dev_scan_mm ?? null;
  if (mode === "fit") return fitResidual.get(p.id) ?? null;
  return null;
}

function deviationNote(p) {
  const mode = colourMode();
  if (mode === "scan") return p.dev_scan_id ? `from scan ${p.dev_scan_id}: ${p.dev_scan_status}` : "";
  if (mode === "fit") return fitResidual.has(p.id) ? "from its feature's live fit" : "no fit";
  return "";
}

$("colour-by").addEventListener("change", () => refreshPoints());

// ------------------------------------------------------------------ plan
let hasPlan = true;
function refreshPlan() {
  if (!hasPlan) return;
  api("/api/plan")
    .then((plan) => {
      const el = $("plan");
      el.hidden = false;
      const items = plan.features.map((f) => {
        if (f.from_scan) return `<li>${escapeHtml(f.name)} (${f.kind}): from the scan</li>`;
        const cls = f.name === plan.current ? "current" : f.n_points >= f.n_needed ? "done" : "";
        const fit = f.fit
          ? `form ${fmt(f.fit.form_mm)} mm${f.fit.radius_mm !== null ? `, radius ${fmt(f.fit.radius_mm)} mm` : ""}`
          : escapeHtml(f.fit_error || "");
        return `<li class="${cls}" data-feature="${escapeHtml(f.name)}">${escapeHtml(f.name)} (${f.kind}): ${f.n_points}/${f.n_needed} points; ${fit}</li>`;
      });
      const head = plan.current ? `probing ${escapeHtml(plan.current)}` : "plan complete";
      el.innerHTML = `<div>${head}</div><ul>${items.join("")}</ul>`;
      const before = fitResidual.size;
      fitResidual = new Map();
      for (const f of plan.features) {
        if (!f.fit) continue;
        f.point_ids.forEach((id, k) => fitResidual.set(id, f.fit.residuals_mm[k]));
      }
      drawFeatures(plan.features);
      if (before !== fitResidual.size) drawPoints(points);
    })
    .catch(() => {
      hasPlan = false; // served without a plan
    });
}

$("points").addEventListener("click", (ev) => {
  const b = ev.target.closest("button[data-action]");
  if (!b) return;
  api(`/api/points/${b.dataset.id}/${b.dataset.action}`, { method: "POST" })
    .then(refreshPoints)
    .catch(showError);
});

for (const id of ["export-csv", "export-ply"]) {
  if (token) $(id).href += `?token=${encodeURIComponent(token)}`;
}

// ------------------------------------------------------------------ 3-D view
const holder = $("view3d");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
holder.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x111122);
const camera = new THREE.PerspectiveCamera(45, 1, 0.1, 1e5);
camera.position.set(300, -300, -300);
camera.up.set(0, -1, 0); // the rig's world: x right, y down, z forward
const controls = new OrbitControls(camera, renderer.domElement);
scene.add(new THREE.AxesHelper(50));
const grid = new THREE.GridHelper(400, 20, 0x666666, 0x333333);
scene.add(grid);
scene.add(new THREE.AmbientLight(0xffffff, 0.6));
const sun = new THREE.DirectionalLight(0xffffff, 0.8);
sun.position.set(1, -1, -1);
scene.add(sun);
const pointGroup = new THREE.Group();
scene.add(pointGroup);
const cloudGroup = new THREE.Group();
scene.add(cloudGroup);
const featureGroup = new THREE.Group();
scene.add(featureGroup);

// Drawn when something changed (the view moved, new content), not at every animation
// frame: on a machine without a GPU the software renderer would take a core.
let renderPending = false;
function requestRender() {
  if (renderPending) return;
  renderPending = true;
  requestAnimationFrame(() => {
    renderPending = false;
    renderer.render(scene, camera);
  });
}
controls.addEventListener("change", requestRender);
requestRender();

function resize() {
  const w = holder.clientWidth || 400;
  const h = holder.clientHeight || 300;
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  requestRender();
}
window.addEventListener("resize", resize);
resize();

// The colour scales: the press's own std from green (0) to red (the operator's limit and
// beyond; the rig's part, the same for every point, left out); a deviation from blue
// (-range) through green (0) to red (+range), the range symmetric about 0, the largest
// deviation shown (at least MIN_RANGE_MM).
const MIN_RANGE_MM = 0.01;
const NO_VALUE = new THREE.Color(0x888888);

function stdColour(std, limit) {
  if (std === null || std === undefined) return NO_VALUE;
  const t = Math.min(1, std / limit);
  return new THREE.Color().setHSL((1 - t) * 0.33, 0.9, 0.5);
}

function deviationColour(d, range) {
  if (d === null || d === undefined) return NO_VALUE;
  const t = Math.max(-1, Math.min(1, d / range)); // blue -1, green 0, red +1
  return new THREE.Color().setHSL((1 - t) * 0.33, 0.9, 0.5);
}

function showLegend(mode, range) {
  const legend = $("legend");
  legend.dataset.mode = mode;
  if (mode === "std") {
    legend.dataset.range = range;
    legend.innerHTML =
      `the press's own std, mm<div class="bar" style="background: linear-gradient(to right, hsl(119,90%,50%), hsl(0,90%,50%))"></div>` +
      `<div class="ends"><span>0</span><span>${fmtLimit(range)}${range === limitMm ? " (the limit)" : ""}</span></div>`;
    return;
  }
  const what = mode === "scan" ? "deviation from the scan, mm" : "deviation from the feature's fit, mm";
  legend.dataset.range = range;
  legend.innerHTML =
    `${what}<div class="bar" style="background: linear-gradient(to right, hsl(238,90%,50%), hsl(119,90%,50%), hsl(0,90%,50%))"></div>` +
    `<div class="ends"><span>${fmt(-range)}</span><span>0</span><span>+${fmt(range)}</span></div>`;
}

function drawPoints(list) {
  pointGroup.clear();
  const kept = list.filter((p) => !p.deleted && p.status === "ok");
  const mode = colourMode();
  const devs = kept.map((p) => deviationOf(p, mode)).filter((d) => d !== null);
  const range = mode === "std" ? stdRange() : Math.max(MIN_RANGE_MM, ...devs.map(Math.abs));
  showLegend(mode, range);
  const ball = new THREE.SphereGeometry(ballRadius(kept), 16, 12);
  for (const p of kept) {
    const colour = mode === "std" ? stdColour(p.std_press_mm, range) : deviationColour(deviationOf(p, mode), range);
    const m = new THREE.Mesh(ball, new THREE.MeshBasicMaterial({ color: colour }));
    m.position.set(...p.p_mm);
    pointGroup.add(m);
  }
  frame();
}

// The std scale's red end: the operator's limit, or before the page knows it the largest
// press std drawn.
function stdRange() {
  if (limitMm) return limitMm;
  const stds = points.map((p) => p.std_press_mm).filter((s) => s !== null && s !== undefined);
  return Math.max(MIN_RANGE_MM, ...stds);
}

// A probed point's ball: 2 mm, or a hundredth of what is drawn (seen in a whole part's view).
function ballRadius(kept) {
  const box = new THREE.Box3();
  for (const p of kept) box.expandByPoint(new THREE.Vector3(...p.p_mm));
  if (cloudGroup.children.length) box.union(new THREE.Box3().setFromObject(cloudGroup));
  return box.isEmpty() ? 2 : Math.max(2, box.getSize(new THREE.Vector3()).length() / 100);
}

function drawCloud(xyz) {
  cloudGroup.clear();
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.BufferAttribute(xyz, 3));
  const material = new THREE.PointsMaterial({ color: 0xb0b0c0, size: 1.5, sizeAttenuation: false });
  cloudGroup.add(new THREE.Points(geometry, material));
  $("view3d").dataset.cloudPoints = xyz.length / 3;
  drawPoints(points);
}

// A plan's fitted features: planes as patches over their points, circles as rings,
// cylinders as open tubes and lines as segments over their points' length, spheres as
// wire spheres (cones, slots and points are listed in the plan panel only).
const FEATURE_COLOUR = 0x66aaff;
function drawFeatures(features) {
  featureGroup.clear();
  for (const f of features) {
    const mesh = f.fit ? featureMesh(f.kind, f.fit.geometry, f.fit.contact_mm) : null;
    if (mesh) {
      mesh.name = f.name;
      featureGroup.add(mesh);
    }
  }
  $("view3d").dataset.features = featureGroup.children.length;
  requestRender();
}

function featureMesh(kind, g, contact) {
  const centre = new THREE.Vector3(...(g.centre || g.point || g.apex || [0, 0, 0]));
  const dir = new THREE.Vector3(...(g.normal || g.axis || [0, 0, 1])).normalize();
  const pts = contact.map((c) => new THREE.Vector3(...c));
  const material = new THREE.MeshBasicMaterial({
    color: FEATURE_COLOUR, transparent: true, opacity: 0.35, side: THREE.DoubleSide,
  });
  const wire = new THREE.MeshBasicMaterial({ color: FEATURE_COLOUR, wireframe: true });
  const along = pts.map((p) => p.clone().sub(centre).dot(dir));
  let mesh = null;
  let up = new THREE.Vector3(0, 0, 1); // the geometry's own axis
  if (kind === "plane") {
    const mid = pts.reduce((a, p) => a.add(p), new THREE.Vector3()).multiplyScalar(1 / pts.length);
    const size = Math.max(10, 1.2 * Math.max(...pts.map((p) => 2 * p.distanceTo(mid))));
    mesh = new THREE.Mesh(new THREE.PlaneGeometry(size, size), material);
    centre.copy(mid).sub(dir.clone().multiplyScalar(mid.clone().sub(centre).dot(dir)));
  } else if (kind === "circle") {
    mesh = new THREE.Mesh(new THREE.TorusGeometry(g.radius_mm, Math.max(0.3, g.radius_mm / 40), 8, 64), material);
  } else if (kind === "cylinder") {
    const lo = Math.min(...along);
    const hi = Math.max(...along);
    const length = Math.max(1, hi - lo);
    mesh = new THREE.Mesh(new THREE.CylinderGeometry(g.radius_mm, g.radius_mm, length, 48, 1, true), material);
    up = new THREE.Vector3(0, 1, 0);
    centre.add(dir.clone().multiplyScalar((lo + hi) / 2));
  } else if (kind === "sphere") {
    mesh = new THREE.Mesh(new THREE.SphereGeometry(g.radius_mm, 24, 16), wire);
  } else if (kind === "line") {
    const ends = [Math.min(...along), Math.max(...along)].map((t) => centre.clone().add(dir.clone().multiplyScalar(t)));
    return new THREE.Line(new THREE.BufferGeometry().setFromPoints(ends), new THREE.LineBasicMaterial({ color: FEATURE_COLOUR }));
  } else {
    return null;
  }
  mesh.quaternion.setFromUnitVectors(up, dir);
  mesh.position.copy(centre);
  return mesh;
}

// The camera framed on what is drawn (the points and the cloud) when either changes.
function frame() {
  requestRender();
  const box = new THREE.Box3();
  for (const group of [pointGroup, cloudGroup]) {
    if (group.children.length) box.union(new THREE.Box3().setFromObject(group));
  }
  if (box.isEmpty()) return;
  const centre = box.getCenter(new THREE.Vector3());
  const size = Math.max(50, box.getSize(new THREE.Vector3()).length());
  controls.target.copy(centre);
  grid.position.copy(centre);
  camera.position.copy(centre).add(new THREE.Vector3(size, -size, -size));
  controls.update();
}


function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

connect();
refreshPoints();
