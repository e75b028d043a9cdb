// The operator's page: live view over the WebSocket, presses, the points table, the 3-D view.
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

// ------------------------------------------------------------------ live view
let version = -1;
function showLive(msg) {
  $("live-left").src = `data:image/jpeg;base64,${msg.left}`;
  $("live-right").src = `data:image/jpeg;base64,${msg.right}`;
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
      ? `pose ok: tip std ${fmt(p.std_mm)} mm, faces ${p.faces.join(",")}`
      : `${p.status}: ${p.reason}`;
  statusUpdate(msg);
}

function statusUpdate(msg) {
  $("rate").textContent = `live ${fmt(msg.rate_hz, 1)} Hz${msg.live_error ? ` (${msg.live_error})` : ""}`;
  if (msg.version !== version) {
    version = msg.version;
    refreshPoints();
  }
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
  });
  api("/api/state").then((s) => {
    $("session").textContent = `session ${s.session}`;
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
    el.textContent = `accepted: point ${r.point_id} (${fmt(x)}, ${fmt(y)}, ${fmt(z)}) mm +- ${fmt(r.std_mm)} mm`;
    beep();
  } else {
    el.textContent = `${r.status.toUpperCase()}: ${r.reason}; take it again`;
  }
}

$("press").addEventListener("click", () => {
  $("press").disabled = true;
  api("/api/press", { method: "POST" })
    .then((r) => {
      showPress(r);
      refreshPoints();
    })
    .catch((e) => showError(e))
    .finally(() => {
      $("press").disabled = false;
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
        `<td>${fmt(p.std_mm)}</td><td>${escapeHtml(p.status)}</td><td>${p.faces.join(",")}</td>` +
        `<td><button type="button" data-action="${action}" data-id="${p.id}">${action}</button></td></tr>`
      );
    });
    $("points").tBodies[0].innerHTML = rows.join("");
    drawPoints(list);
    refreshPlan();
  });
}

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

function resize() {
  const w = holder.clientWidth || 400;
  const h = holder.clientHeight || 300;
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}
window.addEventListener("resize", resize);
resize();

function colourOf(p) {
  // green for the best predicted std, to red at 0.1 mm and beyond
  const t = Math.min(1, (p.std_mm ?? 0.1) / 0.1);
  return new THREE.Color().setHSL((1 - t) * 0.33, 0.9, 0.5);
}

function drawPoints(list) {
  pointGroup.clear();
  const kept = list.filter((p) => !p.deleted && p.status === "ok");
  const ball = new THREE.SphereGeometry(2, 16, 12);
  for (const p of kept) {
    const m = new THREE.Mesh(ball, new THREE.MeshStandardMaterial({ color: colourOf(p) }));
    m.position.set(...p.p_mm);
    pointGroup.add(m);
  }
  if (kept.length) {
    const box = new THREE.Box3().setFromObject(pointGroup);
    const centre = box.getCenter(new THREE.Vector3());
    const size = Math.max(50, box.getSize(new THREE.Vector3()).length());
    controls.target.copy(centre);
    grid.position.copy(centre);
    camera.position.copy(centre).add(new THREE.Vector3(size, -size, -size));
    controls.update();
  }
}

function animate() {
  controls.update();
  renderer.render(scene, camera);
  requestAnimationFrame(animate);
}
animate();

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

connect();
refreshPoints();
