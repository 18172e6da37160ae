// The viewer page: picks a rig, opens one stream per view, poses joints,
// plays clips, compares methods side by side, edits bones blending,
// subdivides and analyzes. `window.skinwire` exposes the page's state
// (frames per view and encoding, connection states, errors) for people and
// for the browser test.

import { PerspectiveCamera, WebGLRenderer } from './vendor/three/build/three.module.js';
import { OrbitControls } from './vendor/three/examples/jsm/controls/OrbitControls.js';
import { MeshoptDecoder } from './vendor/three/examples/jsm/libs/meshopt_decoder.module.js';
import { Api, ApiError } from './api.js';
import { onClicks, rayAt } from './picking.js';
import { deltaRotation, poseOf } from './posing.js';
import { Stream } from './stream.js';
import { View, frame } from './view.js';

const $ = (id) => document.getElementById(id);
const METHODS = ['lbs', 'bones_blending', 'dqs', 'cor', 'rigid'];
const params = new URLSearchParams(location.search);

const api = new Api();
const state = {
  ready: false,
  loading: false,
  rigs: [],
  rigIds: [null, null],
  methods: ['lbs', 'bones_blending'],
  encoding: 'f32',
  split: false,
  watch: params.get('channel'),
  angles: new Map(), // joint name → { swing1, swing2, twist } in degrees
  morph: new Map(), // mesh index (decimal) → weights, for meshes whose sliders moved
  selected: null,
  pick: null, // the last click: { id, view, ray, pending, hit, seq }
  clip: { index: null, playing: false, time: 0, speed: 1, last: 0 },
  messages: [],
  status: 'connecting',
};
const views = [new View('a'), new View('b')];
views[0].onFit = (v) => frameCamera(v.bounds);
const streams = [null, null];

window.skinwire = { state, views, streams };

function say(text, kind = 'info') {
  state.messages.push({ text, kind, at: Date.now() });
  if (kind === 'error') console.warn(`skinwire: ${text}`);
  const box = $('messages');
  const p = document.createElement('p');
  p.className = kind;
  p.textContent = text;
  box.prepend(p);
  while (box.children.length > 6) box.lastChild.remove();
}

function problemText(e) {
  return e instanceof ApiError ? `${e.problem.title ?? 'Error'}: ${e.message}` : e.message;
}

// ---------- rendering

const renderer = new WebGLRenderer({ canvas: $('canvas'), antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(devicePixelRatio, 2));
const camera = new PerspectiveCamera(40, 1, 0.01, 100);
const controls = new OrbitControls(camera, renderer.domElement);
window.skinwire.camera = camera;

function frameCamera(bounds) {
  const stage = $('stage');
  camera.aspect = stage.clientWidth / activeViews().length / Math.max(stage.clientHeight, 1);
  frame(camera, controls, bounds);
}

function activeViews() {
  return state.split ? [0, 1] : [0];
}

function render(now) {
  advanceClip(now);
  const stage = $('stage');
  const w = stage.clientWidth;
  const h = stage.clientHeight;
  if (renderer.domElement.width !== Math.floor(w * renderer.getPixelRatio())
      || renderer.domElement.height !== Math.floor(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
  }
  const active = activeViews();
  const vw = w / active.length;
  camera.aspect = vw / Math.max(h, 1);
  camera.updateProjectionMatrix();
  renderer.setScissorTest(true);
  const drawn = [];
  active.forEach((i, k) => {
    const v = views[i];
    drawn[i] = v.upload();
    renderer.setViewport(k * vw, 0, vw, h);
    renderer.setScissor(k * vw, 0, vw, h);
    renderer.render(v.scene, camera);
  });
  const t = performance.now();
  active.forEach((i) => {
    if (drawn[i] && views[i].drawnSentAt !== undefined) views[i].stats.latencyMs = t - views[i].drawnSentAt;
  });
  requestAnimationFrame(render);
}

// A table row of text cells, the first a header: names that came from an
// upload (joints, rigs) are set as text, never parsed as markup.
function row(cells) {
  const tr = document.createElement('tr');
  cells.forEach((text, k) => {
    const cell = document.createElement(k === 0 ? 'th' : 'td');
    cell.textContent = text;
    tr.append(cell);
  });
  return tr;
}

function headerRow(cells) {
  const tr = document.createElement('tr');
  for (const text of cells) {
    const th = document.createElement('th');
    th.textContent = text;
    tr.append(th);
  }
  return tr;
}

setInterval(() => {
  const rows = activeViews().map((i) => {
    const v = views[i];
    const r = v.rates();
    v.stats.fps = r.fps;
    v.stats.bytesPerSecond = r.bytesPerSecond;
    const lat = v.stats.latencyMs === null ? '—' : `${v.stats.latencyMs.toFixed(1)} ms`;
    return row([i ? 'right' : 'left', `${r.fps} fps`, lat, `${(r.bytesPerSecond / 1024).toFixed(0)} KiB/s`]);
  });
  $('stats').replaceChildren(headerRow(['', 'frames', 'pose→drawn', 'received']), ...rows);
}, 250);

// ---------- connection state

function showStatus() {
  const states = activeViews().map((i) => streams[i]?.state ?? 'idle');
  const s = states.includes('error') ? 'error' : states.every((x) => x === 'live') ? 'live' : 'connecting';
  state.status = s;
  const el = $('status');
  el.textContent = s;
  el.className = `state ${s}`;
}

function openStreams() {
  for (const s of streams) s?.close();
  streams.fill(null);
  for (const i of activeViews()) {
    const id = state.rigIds[i];
    if (!id) continue;
    const enc = state.encoding;
    const path = state.watch
      ? `/v1/rigs/${id}/watch?channel=${encodeURIComponent(state.watch)}${enc === 'mq16' ? '&encoding=mq16' : ''}`
      : `/v1/rigs/${id}/stream?encoding=${enc}`;
    streams[i] = new Stream(api, path, {
      meshopt: MeshoptDecoder,
      onFrame: (f) => views[i].receive(f),
      onText: (m) => picked(i, m),
      onState: (s, detail) => {
        if (detail) say(`${i ? 'right' : 'left'} view: ${detail}`, s === 'error' ? 'error' : 'info');
        showStatus();
      },
    });
  }
  sendPose();
}

// ---------- posing and clips

function anglesOf(name) {
  if (!state.angles.has(name)) state.angles.set(name, { swing1: 0, swing2: 0, twist: 0 });
  return state.angles.get(name);
}

function sendPose() {
  if (state.watch) return;
  const clip = state.clip;
  for (const i of activeViews()) {
    const v = views[i];
    const s = streams[i];
    if (!v.joints || !s) continue;
    const method = state.methods[i];
    if (clip.index !== null) {
      const c = v.rig.clips[clip.index];
      const time = c ? c.start + clip.time : 0;
      s.send((seq) => ({ seq, method, normals: true, clip: { index: clip.index, time } }));
      v.poseGizmos(null, clip.index, time);
    } else {
      for (const j of v.joints) j.angles = anglesOf(j.name);
      const pose = poseOf(v.joints);
      if (state.morph.size) pose.morph = Object.fromEntries(state.morph);
      s.send((seq) => ({ seq, method, normals: true, pose }));
      v.poseGizmos((j) => deltaRotation(j.axes, j.angles));
    }
  }
}

function advanceClip(now) {
  const c = state.clip;
  const dt = c.last ? (now - c.last) / 1000 : 0;
  c.last = now;
  if (!c.playing || c.index === null) return;
  const clip = views[0].rig?.clips[c.index];
  if (!clip) return;
  const d = Math.max(clip.duration, 1e-6);
  c.time = (c.time + dt * c.speed) % d;
  $('scrub').value = String(c.time / d);
  sendPose();
}

function buildJoints() {
  const box = $('joints');
  box.replaceChildren();
  const v = views[0];
  if (!v.joints) return;
  for (const j of v.joints) {
    const row = document.createElement('div');
    row.className = 'joint';
    row.dataset.joint = j.name;
    const title = document.createElement('button');
    title.textContent = j.name;
    title.className = 'joint-name';
    title.id = `joint-${j.index}`;
    title.onclick = () => selectJoint(j.name);
    row.append(title);
    for (const [key, label] of [['swing1', 'swing'], ['swing2', 'swing'], ['twist', 'twist']]) {
      const input = document.createElement('input');
      input.type = 'range';
      input.min = '-180';
      input.max = '180';
      input.step = '1';
      input.value = String(anglesOf(j.name)[key]);
      input.title = `${j.name} ${label} (°)`;
      input.id = `joint-${j.index}-${key}`;
      input.oninput = () => {
        anglesOf(j.name)[key] = Number(input.value);
        stopClip();
        sendPose();
      };
      row.append(input);
    }
    box.append(row);
  }
}

// Morph weights by mesh index (a key every morphable mesh has), only for
// meshes whose sliders were moved: the others keep their defaults.
function buildMorph() {
  const sets = views[0].rig?.morph ?? [];
  $('morph-section').hidden = !sets.length;
  const sel = $('morph-mesh');
  const keep = sel.value;
  sel.replaceChildren(...sets.map((m, i) => new Option(`${m.keys[0]} (${m.target_count})`, String(i))));
  if (keep && Number(keep) < sets.length) sel.value = keep;
  sel.onchange = () => buildMorphSliders(sets[Number(sel.value)]);
  buildMorphSliders(sets[Number(sel.value || 0)]);
}

function buildMorphSliders(set) {
  const box = $('morph');
  box.replaceChildren();
  if (!set) return;
  const key = String(set.mesh);
  for (let t = 0; t < set.target_count; t++) {
    const row = document.createElement('label');
    row.className = 'morph-target';
    row.append(set.targets[t] ?? `target ${t}`);
    const input = document.createElement('input');
    input.type = 'range';
    input.min = '0';
    input.max = '1';
    input.step = '0.01';
    input.id = `morph-${set.mesh}-${t}`;
    input.value = String((state.morph.get(key) ?? set.weights)[t]);
    input.oninput = () => {
      const w = (state.morph.get(key) ?? set.weights).slice();
      w[t] = Number(input.value);
      state.morph.set(key, w);
      stopClip();
      sendPose();
    };
    row.append(input);
    box.append(row);
  }
}

// ---------- picking: the server casts the click's ray at the view's frame

let pickId = 0;

function pick(e) {
  const active = activeViews();
  const { view, origin, direction } = rayAt(camera, renderer.domElement, e.clientX, e.clientY, active.length);
  const i = active[view];
  if (state.watch) {
    say('picking casts at a pose stream: a watched channel has none', 'info');
    return;
  }
  const s = streams[i];
  const id = ++pickId;
  if (!s?.request({ raycast: { id, rays: [{ origin, direction }] } })) return;
  state.pick = { id, view: i, ray: { origin, direction }, pending: true, hit: null, seq: null };
}

function picked(i, msg) {
  if (state.pick?.id !== msg.id) return;
  if (msg.type === 'error') {
    state.pick = { ...state.pick, pending: false, hit: null, error: msg.problem };
    say(`pick: ${msg.problem?.detail ?? 'the server refused it'}`, 'error');
    return;
  }
  if (msg.type !== 'raycast') return;
  const hit = msg.rays[0]?.hits[0] ?? null;
  state.pick = { ...state.pick, pending: false, hit, seq: msg.seq };
  views.forEach((v, k) => v.highlight.set(k === i && hit ? hit.triangle.vertices : null, v.drawn));
  if (!hit) {
    $('picked').textContent = 'nothing';
    return;
  }
  const t = hit.triangle;
  const joint = hit.joint.name || `joint ${hit.joint.index}`;
  $('picked').textContent = `${joint}: triangle ${t.index} of mesh ${t.mesh}, primitive ${t.primitive}, ${hit.distance.toFixed(3)} away`;
  if (hit.joint.name) selectJoint(hit.joint.name);
}

function selectJoint(name) {
  state.selected = name;
  for (const row of document.querySelectorAll('.joint')) row.classList.toggle('selected', row.dataset.joint === name);
  $('subdivide').disabled = !name || !!state.watch;
  $('analyze').disabled = !name;
  $('selected').textContent = name ?? 'none';
}

function resetPose() {
  state.angles.clear();
  state.morph.clear();
  buildMorph();
  stopClip();
  buildJoints();
  sendPose();
}

function stopClip() {
  state.clip.index = null;
  state.clip.playing = false;
  $('play').textContent = 'Play';
}

function buildClips() {
  const sel = $('clip');
  sel.replaceChildren(new Option('(pose)', ''));
  for (const c of views[0].rig?.clips ?? []) sel.append(new Option(`${c.name} (${c.duration.toFixed(2)} s)`, String(c.index)));
  sel.disabled = !!state.watch;
}

// ---------- rigs

async function refreshRigs(select) {
  try {
    state.rigs = await api.listRigs();
  } catch (e) {
    if (e.status === 401) {
      say('this server needs a token: enter it under "Token"', 'error');
      $('token-box').hidden = false;
    } else say(problemText(e), 'error');
    return;
  }
  const sel = $('rig');
  sel.replaceChildren(...state.rigs.map((r) => new Option(`${r.name} (${r.vertex_count} v)`, r.id)));
  const want = select ?? state.rigIds[0] ?? params.get('rig') ?? state.rigs[0]?.id;
  if (want && state.rigs.some((r) => r.id === want)) {
    sel.value = want;
    await useRig(want);
  } else if (!state.rigs.length) say('no rigs yet: drop a .glb or .gltf on the page to upload one');
}

// Each useRig call is one generation; a slower, older one gives way.
let generation = 0;

async function loadView(i, id, gen) {
  const rig = state.rigs.find((r) => r.id === id) ?? (await api.json('GET', `/v1/rigs/${id}`));
  const glb = await api.gltf(id);
  if (gen !== generation || !(await views[i].load(rig, glb, () => gen === generation))) return false;
  state.rigIds[i] = id;
  return true;
}

async function useRig(id, right = id) {
  const gen = ++generation;
  state.loading = true;
  try {
    stopClip();
    if (!(await loadView(0, id, gen)) || !(await loadView(1, right, gen))) return;
    state.morph.clear();
    buildJoints();
    buildMorph();
    buildClips();
    buildBonesBlending();
    selectJoint(views[0].joints.some((j) => j.name === state.selected) ? state.selected : null);
    views.forEach((v) => (v.gizmosVisible = $('gizmos').checked));
    $('label-b').textContent = right === id ? '' : `subdivided: ${views[1].rig.name}`;
    openStreams();
  } catch (e) {
    say(`could not open the rig: ${problemText(e)}`, 'error');
  } finally {
    if (gen === generation) state.loading = false;
  }
}

async function upload(file) {
  say(`uploading ${file.name}…`);
  try {
    const rig = await api.upload(file);
    say(`stored ${rig.name}: ${rig.vertex_count} vertices, ${rig.joints.length} joints`);
    await refreshRigs(rig.id);
  } catch (e) {
    say(`upload refused: ${problemText(e)}`, 'error');
  }
}

// ---------- bones blending, subdivision, analysis

function buildBonesBlending() {
  const box = $('bb');
  box.replaceChildren();
  const bb = views[0].rig?.bones_blending;
  if (!bb) return;
  $('bb-binding').value = bb.binding;
  for (const j of bb.joints) {
    const row = document.createElement('div');
    row.className = 'bb-joint';
    row.dataset.joint = j.joint;
    const name = document.createElement('span');
    name.textContent = `${j.joint} → ${j.child ?? '—'}`;
    const num = (key, value) => {
      const input = document.createElement('input');
      input.type = 'number';
      input.step = '0.01';
      input.placeholder = key;
      input.title = key;
      input.className = key;
      if (value !== null && value !== undefined) input.value = String(value);
      return input;
    };
    const curve = document.createElement('select');
    curve.className = 't_curve';
    for (const c of ['linear', 'smoothstep']) curve.append(new Option(c, c));
    curve.value = j.t_curve ?? 'linear';
    row.append(name, num('t_min', j.t_min), num('t_max', j.t_max), curve);
    box.append(row);
  }
}

async function applyBonesBlending() {
  const id = state.rigIds[0];
  const joints = [...document.querySelectorAll('.bb-joint')].map((row) => {
    const j = { joint: row.dataset.joint, t_curve: row.querySelector('.t_curve').value };
    for (const k of ['t_min', 't_max']) {
      const v = row.querySelector(`.${k}`).value;
      if (v !== '') j[k] = Number(v);
    }
    return j;
  });
  try {
    const rig = await api.setBonesBlending(id, { binding: $('bb-binding').value, joints });
    for (const v of views) if (v.rig?.id === rig.id) v.rig = rig;
    state.rigs = state.rigs.map((r) => (r.id === rig.id ? rig : r));
    buildBonesBlending();
    say(`bones blending set: ${rig.bones_blending.bound_vertices} vertices bound`);
    sendPose();
  } catch (e) {
    say(`bones blending refused: ${problemText(e)}`, 'error');
  }
}

async function subdivideSelected() {
  const id = state.rigIds[0];
  try {
    const rig = await api.subdivide(id, { joints: [state.selected], scheme: '1:4', levels: 1 });
    say(`subdivided ${state.selected}: ${rig.name}, ${rig.vertex_count} vertices`);
    state.rigs = await api.listRigs();
    $('split').checked = true;
    state.split = true;
    await useRig(id, rig.id);
  } catch (e) {
    say(`subdivision refused: ${problemText(e)}`, 'error');
  }
}

function stat(s) {
  return s ? `${s.max.toFixed(1)} / ${s.mean.toFixed(1)}` : '—';
}

async function analyze() {
  const out = [];
  for (const i of activeViews()) {
    const v = views[i];
    const method = state.methods[i];
    const request = { joints: [state.selected], methods: [method] };
    if (state.clip.index !== null) request.clip = { index: state.clip.index, time: v.rig.clips[state.clip.index].start + state.clip.time };
    else request.pose = poseOf(v.joints);
    try {
      const a = await api.analyze(v.rig.id, request);
      const m = a.methods[0];
      const j = m.joints[0];
      out.push(row([`${i ? 'right' : 'left'} · ${method}`, stat(j.curvature_deg), stat(j.distance_change),
        j.axis_ratio ? j.axis_ratio.min.toFixed(2) : '—', m.volume ? m.volume.ratio.toFixed(3) : '—']));
    } catch (e) {
      say(`analysis refused: ${problemText(e)}`, 'error');
    }
  }
  const table = document.createElement('table');
  table.append(headerRow([state.selected, 'curvature° max/mean', 'distance max/mean', 'axis min', 'volume']), ...out);
  $('analysis').replaceChildren(table);
}

// ---------- controls

function methodSelect(el, i) {
  el.replaceChildren(...METHODS.map((m) => new Option(m, m)));
  el.value = state.methods[i];
  el.onchange = () => {
    state.methods[i] = el.value;
    sendPose();
  };
}

methodSelect($('method-a'), 0);
methodSelect($('method-b'), 1);
$('encoding').value = state.encoding;
$('encoding').onchange = () => {
  state.encoding = $('encoding').value;
  openStreams();
};
$('split').onchange = () => {
  state.split = $('split').checked;
  $('stage').classList.toggle('split', state.split);
  if (views[0].bounds) frameCamera(views[0].bounds);
  openStreams();
};
$('rig').onchange = () => useRig($('rig').value);
onClicks(renderer.domElement, pick);
$('reset').onclick = resetPose;
$('gizmos').onchange = () => views.forEach((v) => (v.gizmosVisible = $('gizmos').checked));
$('clip').onchange = () => {
  const v = $('clip').value;
  state.clip.index = v === '' ? null : Number(v);
  state.clip.time = 0;
  sendPose();
};
$('play').onclick = () => {
  if (state.clip.index === null && views[0].rig?.clips.length) {
    state.clip.index = Number($('clip').value || 0);
    $('clip').value = String(state.clip.index);
  }
  state.clip.playing = !state.clip.playing && state.clip.index !== null;
  $('play').textContent = state.clip.playing ? 'Pause' : 'Play';
};
$('scrub').oninput = () => {
  const clip = views[0].rig?.clips[state.clip.index];
  if (!clip) return;
  state.clip.time = Number($('scrub').value) * clip.duration;
  sendPose();
};
$('speed').onchange = () => {
  const s = Number($('speed').value);
  state.clip.speed = Number.isFinite(s) ? Math.min(Math.max(s, 0.1), 4) : 1;
};
$('bb-apply').onclick = applyBonesBlending;
$('subdivide').onclick = subdivideSelected;
$('analyze').onclick = analyze;
$('token-button').onclick = () => ($('token-box').hidden = !$('token-box').hidden);
$('token-use').onclick = () => {
  api.setToken($('token').value);
  $('token-box').hidden = true;
  refreshRigs();
};
$('file').onchange = () => $('file').files[0] && upload($('file').files[0]);
document.addEventListener('dragover', (e) => {
  e.preventDefault();
  document.body.classList.add('dropping');
});
document.addEventListener('dragleave', () => document.body.classList.remove('dropping'));
document.addEventListener('drop', (e) => {
  e.preventDefault();
  document.body.classList.remove('dropping');
  const f = e.dataTransfer?.files?.[0];
  if (f) upload(f);
});

if (state.watch) {
  say(`watching channel ${state.watch}: frames come from whoever posts to it`);
  $('label-a').textContent = `watching ${state.watch}`;
  for (const id of ['split', 'reset', 'play', 'scrub', 'bb-apply', 'subdivide']) $(id).disabled = true;
}

await MeshoptDecoder.ready;
requestAnimationFrame(render);
await refreshRigs();
state.ready = true;
