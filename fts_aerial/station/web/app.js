// The fts_aerial ground station page: the Foxglove WebSocket protocol (foxglove.sdk.v1) to
// fts-station, a three.js view of the flight, plots, and the commands as the station's
// services. Everything it loads comes from the station itself.
import * as THREE from 'three';
import { OrbitControls } from './vendor/OrbitControls.js';

const STALE_S = 0.3;     // no vehicle state this long: the page says the vehicle is lost
const SILENT_MS = 1000;  // no message from the station this long: the connection is lost
const PLOT_S = 20;       // the plots' window [s]
const HINTS = {
  idle: 'on the floor: Take off lifts it (the cable slack first)',
  takeoff: 'taking off: Land brings it back down, ABORT descends where it is',
  mission: 'in the mission: Go flies to the goal, Land lands beside the payload',
  landing: 'landing: ABORT descends where it is',
  landed: 'landed: thrust cut',
  abort: 'aborting: descending where it is',
};

// -- the Foxglove WebSocket client -------------------------------------------------------------
class Station {
  constructor(url, onState, onStatus) {
    this.url = url; this.onState = onState; this.onStatus = onStatus;
    this.services = {}; this.calls = {}; this.nextCall = 1; this.channel = null;
    this.connect();
  }
  connect() {
    const ws = new WebSocket(this.url, ['foxglove.sdk.v1']);
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    ws.onopen = () => this.onStatus('open');
    ws.onclose = () => { this.onStatus('closed'); setTimeout(() => this.connect(), 1000); };
    ws.onerror = () => {};
    ws.onmessage = (ev) => (typeof ev.data === 'string' ? this.text(JSON.parse(ev.data))
                                                         : this.binary(ev.data));
  }
  text(msg) {
    if (msg.op === 'advertise') {
      for (const ch of msg.channels) {
        if (ch.topic === '/station/state') {
          this.channel = ch.id;
          this.ws.send(JSON.stringify({ op: 'subscribe',
                                        subscriptions: [{ id: 1, channelId: ch.id }] }));
        }
      }
    } else if (msg.op === 'advertiseServices') {
      for (const s of msg.services) this.services[s.name] = s.id;
    } else if (msg.op === 'serviceCallFailure') {
      const done = this.calls[msg.callId];
      delete this.calls[msg.callId];
      if (done) done({ ok: false, message: msg.message });
    }
  }
  binary(buf) {
    const view = new DataView(buf);
    const op = view.getUint8(0);
    if (op === 1) {  // message data: subscription id, receive time, payload
      this.onState(JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 13))));
    } else if (op === 3) {  // service call response: service, call, encoding, payload
      const callId = view.getUint32(5, true);
      const n = view.getUint32(9, true);
      const body = new TextDecoder().decode(new Uint8Array(buf, 13 + n));
      const done = this.calls[callId];
      delete this.calls[callId];
      if (done) done(JSON.parse(body));
    }
  }
  call(name, request) {
    return new Promise((resolve) => {
      const id = this.services[name];
      if (id === undefined || this.ws.readyState !== WebSocket.OPEN) {
        resolve({ ok: false, message: 'not connected to the station' });
        return;
      }
      const callId = this.nextCall++;
      this.calls[callId] = resolve;
      const enc = new TextEncoder();
      const encoding = enc.encode('json');
      const payload = enc.encode(JSON.stringify(request));
      const buf = new Uint8Array(13 + encoding.length + payload.length);
      const view = new DataView(buf.buffer);
      view.setUint8(0, 2);
      view.setUint32(1, id, true);
      view.setUint32(5, callId, true);
      view.setUint32(9, encoding.length, true);
      buf.set(encoding, 13);
      buf.set(payload, 13 + encoding.length);
      this.ws.send(buf);
      setTimeout(() => {
        if (this.calls[callId]) { delete this.calls[callId];
          resolve({ ok: false, message: 'the station did not answer' }); }
      }, 8000);
    });
  }
}

// -- the 3D view (world ENU: z up) -------------------------------------------------------------
const view = document.getElementById('view');
// a browser that gives no WebGL (no GPU and no software fallback) still has the panel, the
// plots and the commands: the view says why it is empty
let renderer = null;
try {
  renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
} catch (err) {
  const note = document.createElement('div');
  note.id = 'no3d';
  note.textContent = 'no 3D view: this browser gives the page no WebGL (' + err.message + ')';
  view.appendChild(note);
}
// a machine without a GPU renders WebGL on its CPU (SwiftShader, llvmpipe): half the pixels,
// at most 5 frames a second, so the page keeps time for its timers and the operator
const gl = renderer ? renderer.getContext() : null;
const info = gl ? gl.getExtension('WEBGL_debug_renderer_info') : null;
const glName = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : '';
const SOFTWARE = /swiftshader|llvmpipe|software/i.test(glName);
const MIN_FRAME_MS = SOFTWARE ? 200 : 0;
if (renderer) {
  renderer.setPixelRatio(SOFTWARE ? 0.5 : 1);
  view.appendChild(renderer.domElement);
}
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x101418);
const camera = new THREE.PerspectiveCamera(50, 1, 0.05, 200);
camera.up.set(0, 0, 1);
camera.position.set(-4, -5, 3.5);
const controls = renderer ? new OrbitControls(camera, renderer.domElement) : null;
if (controls) controls.target.set(0, 0, 1);
scene.add(new THREE.AmbientLight(0xffffff, 0.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.2);
sun.position.set(3, -2, 6);
scene.add(sun);
const grid = new THREE.GridHelper(10, 10, 0x335, 0x223);
grid.rotation.x = Math.PI / 2;
scene.add(grid);
scene.add(new THREE.AxesHelper(0.5));

const vehicle = new THREE.Group();
scene.add(vehicle);
const rotors = [];
const ARM = 0.225;
for (const [x, y] of [[-1, 1], [-1, -1], [1, -1], [1, 1]]) {
  const m = new THREE.Mesh(new THREE.CylinderGeometry(0.127, 0.127, 0.01, 24),
                           new THREE.MeshStandardMaterial({ color: 0x22cc22 }));
  m.rotation.x = Math.PI / 2;
  m.position.set(x * ARM / Math.SQRT2, y * ARM / Math.SQRT2, 0.02);
  vehicle.add(m);
  rotors.push(m);
}
for (const [a, b] of [[0, 2], [1, 3]]) {
  const g = new THREE.BufferGeometry().setFromPoints([rotors[a].position, rotors[b].position]);
  vehicle.add(new THREE.Line(g, new THREE.LineBasicMaterial({ color: 0x999999 })));
}
vehicle.add(new THREE.Mesh(new THREE.BoxGeometry(0.08, 0.08, 0.04),
                           new THREE.MeshStandardMaterial({ color: 0x888888 })));
const payload = new THREE.Mesh(new THREE.SphereGeometry(0.03, 16, 12),
                               new THREE.MeshStandardMaterial({ color: 0x3366ff }));
scene.add(payload);
const cableGeom = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]);
const cableMat = new THREE.LineBasicMaterial({ color: 0xdddddd });
scene.add(new THREE.Line(cableGeom, cableMat));
const goal = new THREE.Mesh(new THREE.SphereGeometry(0.05, 16, 12),
                            new THREE.MeshStandardMaterial({ color: 0x22ff22, transparent: true,
                                                             opacity: 0.5 }));
goal.visible = false;
scene.add(goal);
let fence = null;
const TRACK = 600;
const trackGeom = new THREE.BufferGeometry();
trackGeom.setAttribute('position', new THREE.BufferAttribute(new Float32Array(TRACK * 3), 3));
trackGeom.setDrawRange(0, 0);
scene.add(new THREE.Line(trackGeom, new THREE.LineBasicMaterial({ color: 0xffaa33 })));
const track = [];

// drawn when something changed (a state, the camera, the size), at one animation frame
// asked for then and no more often than drawing takes: no frame is asked for while nothing
// changes, so a page without a GPU (WebGL and compositing in software: SwiftShader,
// llvmpipe) leaves the CPU to its timers, its plots and the operator's input
let frameAsked = false, nextRender = 0;
// what the page spent drawing, and its longest wait for its 100 ms timer [ms]: window.fts.timing
const timing = { renders: 0, renderMs: 0, renderMaxMs: 0, plotMs: 0, tickGapMaxMs: 0 };
function frame() {
  frameAsked = false;
  if (!renderer) return;
  const now = performance.now();
  renderer.render(scene, camera);
  const took = performance.now() - now;
  timing.renders += 1;
  timing.renderMs += took;
  timing.renderMaxMs = Math.max(timing.renderMaxMs, took);
  nextRender = performance.now() + Math.max(MIN_FRAME_MS, 2 * took);
}
function redraw() {
  if (frameAsked) return;
  frameAsked = true;
  const wait = nextRender - performance.now();
  if (wait > 0) setTimeout(() => requestAnimationFrame(frame), wait);
  else requestAnimationFrame(frame);
}
function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  if (renderer) renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  redraw();
}
window.addEventListener('resize', resize);
resize();
if (controls) controls.addEventListener('change', redraw);

function healthColor(h) {
  const lost = Math.min(1, Math.max(0, (1 - h) / 0.5));
  return new THREE.Color(lost, 1 - lost, 0);
}

function draw(s) {
  redraw();
  if (s.position_m) {
    const [x, y, z] = s.position_m;
    const [qw, qx, qy, qz] = s.quaternion_wxyz;
    vehicle.position.set(x, y, z);
    vehicle.quaternion.set(qx, qy, qz, qw);
    const last = track[track.length - 1];
    if (!last || Math.hypot(x - last[0], y - last[1], z - last[2]) > 0.01) {
      track.push([x, y, z]);
      if (track.length > TRACK) track.shift();
      const arr = trackGeom.attributes.position.array;
      track.forEach((p, i) => arr.set(p, 3 * i));
      trackGeom.attributes.position.needsUpdate = true;
      trackGeom.setDrawRange(0, track.length);
    }
  }
  if (s.payload_m) {
    payload.position.set(...s.payload_m);
    const pts = cableGeom.attributes.position.array;
    pts.set(s.position_m, 0);
    pts.set(s.payload_m, 3);
    cableGeom.attributes.position.needsUpdate = true;
    const slack = s.cable_m !== undefined && s.cable_m < 0.59;
    cableMat.color.set(slack ? 0xff9900 : 0xdddddd);
  }
  s.health.forEach((h, i) => rotors[i].material.color.copy(healthColor(h)));
  if (s.goal_m) { goal.visible = true; goal.position.set(...s.goal_m); }
  if (!fence && s.fence_min_m) {
    const lo = s.fence_min_m, hi = s.fence_max_m;
    const box = new THREE.Box3(new THREE.Vector3(...lo), new THREE.Vector3(...hi));
    fence = new THREE.Box3Helper(box, 0xcccc00);
    scene.add(fence);
  }
}

// -- plots ------------------------------------------------------------------------------------
const series = { swing: [], error: [], force: [], torque: [] };
const COLORS = ['#f66', '#6f6', '#69f'];
function plot(id, rows, dashedFrom) {
  const c = document.getElementById(id);
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  // drawn by the CPU (willReadFrequently keeps the canvas out of the GPU): a few lines a
  // state, which a software GPU (SwiftShader) would take far longer to draw and composite
  const g = c.getContext('2d', { willReadFrequently: true });
  g.clearRect(0, 0, w, h);
  if (rows.length < 2) return;
  const t1 = rows[rows.length - 1][0], t0 = t1 - PLOT_S;
  let lo = Infinity, hi = -Infinity;
  for (const r of rows) for (const v of r.slice(1)) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!(hi > lo)) { hi = lo + 1; lo -= 1; }
  const X = (t) => (t - t0) / PLOT_S * w, Y = (v) => h - 4 - (v - lo) / (hi - lo) * (h - 8);
  g.fillStyle = '#888'; g.font = '10px sans-serif';
  g.fillText(hi.toFixed(2), 2, 10); g.fillText(lo.toFixed(2), 2, h - 2);
  for (let k = 1; k < rows[0].length; k++) {
    g.beginPath();
    g.strokeStyle = COLORS[(k - 1) % 3];
    g.setLineDash(dashedFrom !== undefined && k > dashedFrom ? [4, 3] : []);
    let started = false;
    for (const r of rows) {
      if (r[k] === null) continue;
      if (!started) { g.moveTo(X(r[0]), Y(r[k])); started = true; } else g.lineTo(X(r[0]), Y(r[k]));
    }
    g.stroke();
  }
}
function keep(name, row) {
  const a = series[name];
  a.push(row);
  while (a.length && a[0][0] < row[0] - PLOT_S) a.shift();
}

// -- the panel --------------------------------------------------------------------------------
const el = (id) => document.getElementById(id);
let lastState = 0, stateAge = null, connected = false, phase = null;
function setBanner(text) {
  const b = el('banner');
  b.textContent = text;
  b.style.display = text ? 'block' : 'none';
}
function enable() {
  // the station's snapshots arrive at its rate; the vehicle's state may stop within them
  const silent = performance.now() - lastState > SILENT_MS;
  const age = stateAge === null ? Infinity : stateAge + (performance.now() - lastState) / 1000;
  const live = connected && !silent && age < STALE_S;
  for (const id of ['takeoff', 'land', 'goal']) el(id).disabled = !live;
  el('abort').disabled = !connected || silent;  // abort stays at hand while connected
  if (!connected || silent) setBanner('connection to the station lost');
  else if (!live) setBanner(stateAge === null ? 'no vehicle state yet'
                            : 'vehicle lost: no state for ' + age.toFixed(1) + ' s');
  else setBanner('');
  // how old the vehicle's state was when the page first said it was lost [s]
  if (!live && stateAge !== null && lostAtAgeS === null) lostAtAgeS = Math.min(age, 1e9);
  if (live) lostAtAgeS = null;
}
let lostAtAgeS = null;
let lastTick = performance.now();
setInterval(() => {
  const now = performance.now();
  timing.tickGapMaxMs = Math.max(timing.tickGapMaxMs, now - lastTick);
  lastTick = now;
  enable();
}, 100);

const phasesSeen = [];
let statesSeen = 0;
function onState(s) {
  statesSeen += 1;
  lastState = performance.now();
  stateAge = s.state_age_s;
  phase = s.phase;
  if (s.phase && phasesSeen[phasesSeen.length - 1] !== s.phase) phasesSeen.push(s.phase);
  el('phase').textContent = s.phase || '(no flight phases)';
  el('hint').textContent = HINTS[s.phase] || 'goals go to the controller directly';
  draw(s);
  const t = s.t_wall_s;
  if (s.swing_deg) keep('swing', [t, ...s.swing_deg]);
  if (s.error_m !== undefined) keep('error', [t, s.error_m]);
  const f = s.force_hat_n || [null, null, null], ft = s.force_true_n || [null, null, null];
  keep('force', [t, f[2], ft[2], f[0]]);
  const q = s.torque_hat_nm || [null, null, null], qt = s.torque_true_nm || [null, null, null];
  keep('torque', [t, q[0], q[1], q[2], qt[0], qt[1], qt[2]]);
  const p0 = performance.now();
  plot('plot_swing', series.swing);
  plot('plot_error', series.error);
  plot('plot_force', series.force, 1);
  plot('plot_torque', series.torque, 3);
  timing.plotMs += performance.now() - p0;
  const fmt = (v) => (v === null || v === undefined ? '-' : v.map((x) => x.toFixed(3)).join(', '));
  el('vehicle').innerHTML = [
    ['position [m]', fmt(s.position_m)], ['goal [m]', fmt(s.goal_m)],
    ['error [m]', s.error_m === undefined ? '-' : s.error_m.toFixed(3)],
    ['rotor health', s.health.map((h) => h.toFixed(2)).join(' ')],
    ['recovery', s.recovery || '-'],
    ['controller', s.controller_mode || '-'], ['MAVLink link', s.link || '- (no bridge)'],
    ['commands refused', String(s.commands_refused)],
    ['source', s.truth ? 'simulated plant (truth)' : 'estimate']]
    .map(([k, v]) => `<tr><td>${k}</td><td id="v_${k.split(' ')[0]}">${v}</td></tr>`).join('');
  if (s.preflight) {
    const level = { go: 0, warn: 1, 'no-go': 2, 'n/a': 1 };
    el('preflight_verdict').textContent = s.preflight.verdict;
    el('preflight').innerHTML = s.preflight.rows.map((r) =>
      `<tr><td>${r.check}</td><td class="l${level[r.verdict] ?? 1}">${r.verdict}</td>` +
      `<td>${r.seen}${r.fix ? ' - ' + r.fix : ''}</td></tr>`).join('');
  }
  el('nodes').innerHTML = Object.entries(s.nodes)
    .map(([n, v]) => `<tr><td>${n}</td><td class="l${v.level}">${v.message}</td></tr>`).join('');
}

const url = new URL(window.location.href);
const config = await (await fetch('./config.json')).json();
const station = new Station(`ws://${url.hostname}:${config.ws_port}`, onState, (status) => {
  connected = status === 'open';
  enable();
});

async function command(name, extra) {
  const answer = await station.call(`/station/${name}`, { token: el('token').value, ...extra });
  const a = el('answer');
  a.textContent = `${name}: ${answer.message}`;
  a.className = answer.ok ? 'ok' : 'refused';
}
el('takeoff').onclick = () => command('takeoff', {});
el('land').onclick = () => command('land', {});
el('abort').onclick = () => command('abort', {});
el('goal').onclick = () => command('goal', { x: Number(el('gx').value), y: Number(el('gy').value),
                                             z: Number(el('gz').value) });
// for the browser tests
window.fts = { station, phasesSeen, software: SOFTWARE, webgl: renderer !== null,
               get phase() { return phase; },
               get lostAtAgeS() { return lostAtAgeS; }, get statesSeen() { return statesSeen; },
               timing };
