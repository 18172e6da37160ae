// The viewer in a real browser (Debian's chromium through playwright-core),
// against real `skinwire serve` processes that tests/viewer_browser.rs
// starts. Run with `node --experimental-websocket` (Node 20) and:
//   SKINWIRE_URL        a server on a fresh data folder
//   SKINWIRE_TOKEN_URL  a server started with --token $VIEWER_TOKEN
//   VIEWER_TOKEN        that token
//   ARM_GLB, CESIUM     the two rigs to upload
//   HOSTILE             RiggedSimple with a joint named like markup
//   MORPH               MorphArm, a skinned and morphing rig
//   SHOTS               a folder for the screenshots the checks take
//   PEER                tools/peer, where playwright-core is pinned
//   SKINWIRE_BIN        the binary, for a server this script restarts
// Prints one line per check; exits 1 at the first that fails.

import { spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import { createInterface } from 'node:readline';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const env = (k) => {
  const v = process.env[k];
  if (!v) throw new Error(`${k} must be set`);
  return v;
};
const URL_A = env('SKINWIRE_URL');
const URL_T = env('SKINWIRE_TOKEN_URL');
const TOKEN = env('VIEWER_TOKEN');
const ARM = env('ARM_GLB');
const CESIUM = env('CESIUM');
const HOSTILE = env('HOSTILE');
const MORPH = env('MORPH');
const SHOTS = env('SHOTS');
const { chromium } = createRequire(join(env('PEER'), 'package.json'))('playwright-core');

const FLAGS = [
  '--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
  '--disable-component-update', '--disable-sync', '--no-first-run',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
];

function check(ok, what, detail = '') {
  if (!ok) throw new Error(`FAILED: ${what}${detail ? `: ${detail}` : ''}`);
  console.log(`ok: ${what}${detail ? ` (${detail})` : ''}`);
}

async function waitFor(page, fn, arg, what, timeout = 20000) {
  try {
    await page.waitForFunction(fn, arg, { timeout, polling: 50 });
  } catch (e) {
    const state = await page.evaluate(() => JSON.stringify({
      status: window.skinwire?.state.status,
      messages: window.skinwire?.state.messages.slice(-5),
      stats: window.skinwire?.views.map((v) => v.stats),
    })).catch(() => 'no state');
    throw new Error(`FAILED: ${what} within ${timeout} ms; page state ${state}`);
  }
}

/** Watches a page for console errors, page errors and failed requests. */
function watchPage(page, allowed = () => false) {
  const problems = [];
  page.on('console', (m) => {
    if (m.type() === 'error' && !allowed(m.text())) problems.push(`console: ${m.text()}`);
  });
  page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
  page.on('requestfailed', (r) => problems.push(`request failed: ${r.url()} ${r.failure()?.errorText}`));
  page.on('response', (r) => {
    if (r.status() >= 400 && !allowed(`${r.status()} ${r.url()}`)) problems.push(`HTTP ${r.status()}: ${r.url()}`);
  });
  return problems;
}

const profile = mkdtempSync(join(tmpdir(), 'skinwire-chromium-'));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: FLAGS,
  headless: true,
  viewport: { width: 1280, height: 720 },
});

async function openViewer(url) {
  const page = await context.newPage();
  const problems = watchPage(page);
  await page.goto(url);
  await waitFor(page, () => window.skinwire?.state.ready, null, 'the viewer starts');
  return { page, problems };
}

async function uploadThroughPage(page, file) {
  const before = await page.evaluate(() => window.skinwire.state.rigs.length);
  await page.setInputFiles('#file', file);
  await waitFor(page, (n) => window.skinwire.state.rigs.length > n && !window.skinwire.state.loading, before, `${file} uploads`);
  return page.evaluate(() => window.skinwire.state.rigs.at(-1));
}

async function pick(page, id) {
  await page.selectOption('#rig', id);
  await waitFor(page, (rid) => window.skinwire.state.rigIds[0] === rid && !window.skinwire.state.loading, id, 'the rig loads');
}

/** Runs `act`, then waits for a new frame of `encoding` in each of `views`. */
async function framesAfter(page, views, encoding, act, what) {
  const start = await page.evaluate(([vs, e]) => vs.map((v) => window.skinwire.views[v].stats.byEncoding[e]), [views, encoding]);
  await act();
  await waitFor(page, ([vs, e, n]) => vs.every((v, k) => window.skinwire.views[v].stats.byEncoding[e] > n[k]), [views, encoding, start], what);
}

/** Mean absolute RGB difference of two w×h boxes of the rendered canvas. */
async function regionDifference(page, boxes) {
  return page.evaluate((bs) => {
    const src = document.getElementById('canvas');
    const c = document.createElement('canvas');
    c.width = src.width;
    c.height = src.height;
    const ctx = c.getContext('2d');
    ctx.drawImage(src, 0, 0);
    const [a, b] = bs.map((r) => ctx.getImageData(r.x, r.y, r.w, r.h).data);
    let sum = 0;
    let lit = 0;
    for (let i = 0; i < a.length; i += 4) {
      const d = Math.abs(a[i] - b[i]) + Math.abs(a[i + 1] - b[i + 1]) + Math.abs(a[i + 2] - b[i + 2]);
      sum += d / 3;
      if (d > 30) lit++;
    }
    return { mean: sum / (a.length / 4), changed: lit / (a.length / 4) };
  }, boxes);
}

/** The canvas pixel box around joint `name` in view `v` (of the split). */
async function jointBox(page, v, name, half) {
  return page.evaluate(([vi, n, h]) => {
    const { views, camera } = window.skinwire;
    const view = views[vi];
    const j = view.joints.find((x) => x.name === n);
    const p = j.bone.getWorldPosition(j.bone.position.clone()).project(camera);
    const canvas = document.getElementById('canvas');
    const w = canvas.width / 2;
    const x = (p.x + 1) / 2 * w + vi * w;
    const y = (1 - p.y) / 2 * canvas.height;
    return { x: Math.round(x - h), y: Math.round(y - h), w: 2 * h, h: 2 * h };
  }, [v, name, half]);
}

/** `skinwire serve` on `data` at `addr`; resolves to [process, address]. */
function serve(addr, data) {
  const child = spawn(env('SKINWIRE_BIN'), ['serve', '--addr', addr, '--data', data, '--log-format', 'text'], {
    stdio: ['ignore', 'pipe', 'inherit'],
    // Its configuration is its flags: none of this process's SKINWIRE_* variables.
    env: Object.fromEntries(Object.entries(process.env).filter(([k]) => !k.startsWith('SKINWIRE_'))),
  });
  return new Promise((ok, fail) => {
    const lines = createInterface({ input: child.stdout });
    lines.once('line', (l) => {
      const m = /http:\/\/(\S+)/.exec(l);
      if (m) ok([child, m[1]]);
      else fail(new Error(`not a listening line: ${l}`));
      lines.on('line', () => {});
    });
    child.once('exit', (c) => fail(new Error(`server exited with ${c}`)));
  });
}

let exitCode = 0;
try {
  // 1. The page opens cleanly, and the two rigs upload through it.
  const { page, problems } = await openViewer(`${URL_A}/`);
  check(page.url().endsWith('/viewer'), '/ leads to /viewer', page.url());
  const arm = await uploadThroughPage(page, ARM);
  const cesium = await uploadThroughPage(page, CESIUM);
  check(arm.vertex_count > 0 && cesium.vertex_count === 3273, 'the arm and CesiumMan upload by the page',
    `${arm.vertex_count} and ${cesium.vertex_count} vertices`);

  // 2. The arm with a 180° elbow twist, in each encoding.
  await pick(page, arm.id);
  const elbow = await page.evaluate(() => window.skinwire.views[0].joints.find((j) => j.name === 'elbow').index);
  await page.fill(`#joint-${elbow}-twist`, '180');
  for (const enc of ['f32', 'q16', 'mq16']) {
    await framesAfter(page, [0], enc, () => page.selectOption('#encoding', enc), `${enc} frames arrive`);
    const s = await page.evaluate(() => window.skinwire.views[0].stats);
    check(s.errors === 0, `${enc} frames arrive and fit the rig`, `${s.byEncoding[enc]} frames, last seq ${s.lastSeq}`);
  }
  const twisted = await page.evaluate(() => {
    const v = window.skinwire.views[0];
    const pos = v.parts[0].mesh.geometry.attributes.position.array;
    return Array.from(pos.slice(0, 6));
  });
  check(twisted.every(Number.isFinite), 'the drawn positions are finite');

  // 2b. A click on the upper arm (halfway from the shoulder to the elbow,
  // which LBS's 180° twist has collapsed) is a ray the server casts at the
  // view's frame (here an mq16 stream's): the triangle it hit is
  // highlighted from the drawn frame and its joint is named and selected.
  // The hit lies on the drawn triangle by its barycentrics and projects
  // back onto the click.
  const aim = await page.evaluate(() => {
    const { views, camera } = window.skinwire;
    const at = (n) => { const b = views[0].joints.find((x) => x.name === n).bone; return b.getWorldPosition(b.position.clone()); };
    const p = at('shoulder').add(at('elbow')).multiplyScalar(0.5).project(camera);
    const r = document.getElementById('canvas').getBoundingClientRect();
    return { x: r.left + ((p.x + 1) / 2) * r.width, y: r.top + ((1 - p.y) / 2) * r.height };
  });
  await page.mouse.click(aim.x, aim.y);
  await waitFor(page, () => window.skinwire.state.pick && !window.skinwire.state.pick.pending, null, 'the click is answered');
  const hit = await page.evaluate(() => {
    const { state, views, camera } = window.skinwire;
    const v = views[0];
    const h = state.pick.hit;
    if (!h) return { miss: JSON.stringify({ pick: state.pick, bounds: v.bounds, cam: camera.position }) };
    const drawn = h.triangle.vertices.map((i) => Array.from(v.drawn.subarray(3 * i, 3 * i + 3)));
    const p = camera.position.clone().set(...h.point).project(camera);
    const r = document.getElementById('canvas').getBoundingClientRect();
    return {
      joint: h.joint.name, joints: v.joints.map((j) => j.name), drawn, corners: v.highlight.corners(),
      visible: v.highlight.mesh.visible, bary: h.barycentric, point: h.point,
      screen: { x: r.left + ((p.x + 1) / 2) * r.width, y: r.top + ((1 - p.y) / 2) * r.height },
      label: document.getElementById('picked').textContent, selected: document.getElementById('selected').textContent,
      size: v.bounds.radius,
    };
  });
  check(!hit.miss && hit.joints.includes(hit.joint), 'a click on the upper arm hits it and names a joint', hit.miss ?? hit.joint);
  check(hit.visible && hit.corners.every((c, k) => c === hit.drawn[Math.floor(k / 3)][k % 3]),
    'the triangle hit is highlighted where the frame draws it');
  const onTriangle = Math.max(...[0, 1, 2].map((a) => Math.abs(
    hit.bary[0] * hit.drawn[0][a] + hit.bary[1] * hit.drawn[1][a] + hit.bary[2] * hit.drawn[2][a] - hit.point[a])));
  const offClick = Math.hypot(hit.screen.x - aim.x, hit.screen.y - aim.y);
  check(onTriangle < 1e-3 * hit.size && offClick < 2, 'the hit lies on the drawn triangle, under the click',
    `${onTriangle.toExponential(2)} off the triangle, ${offClick.toFixed(2)} px off the click`);
  check(hit.label.startsWith(`${hit.joint}:`) && hit.selected === hit.joint, 'the picked joint is named and selected', hit.label);
  await page.locator('#stage').screenshot({ path: join(SHOTS, 'pick-upper-arm.png') });

  // 3. LBS against bones blending in the split view, same camera and pose.
  await page.selectOption('#encoding', 'f32');
  await page.selectOption('#method-a', 'lbs');
  await page.selectOption('#method-b', 'bones_blending');
  await framesAfter(page, [0, 1], 'f32', () => page.check('#split'), 'both views get frames');
  await page.waitForTimeout(300);
  const boxes = [await jointBox(page, 0, 'elbow', 40), await jointBox(page, 1, 'elbow', 40)];
  const diff = await regionDifference(page, boxes);
  await page.locator('#stage').screenshot({ path: join(SHOTS, 'split-lbs-vs-bones-blending.png') });
  check(diff.changed > 0.05, 'the elbow region differs between LBS and bones blending',
    `${(100 * diff.changed).toFixed(1)}% of ${boxes[0].w}×${boxes[0].h} px changed, mean ${diff.mean.toFixed(1)}`);
  // The same method on both sides draws the same pixels there: the
  // difference above is the method's, not the view's.
  await framesAfter(page, [1], 'f32', () => page.selectOption('#method-b', 'lbs'), 'right view LBS frames');
  await page.waitForTimeout(300);
  const same = await regionDifference(page, boxes);
  check(same.changed < diff.changed / 4, 'with LBS on both sides the elbow regions match',
    `${(100 * same.changed).toFixed(1)}% changed`);
  // 3a. Centers of rotation on the right (computed when the arm was
  // uploaded): its frames arrive and its elbow differs from LBS's, as
  // bones blending's did.
  await framesAfter(page, [1], 'f32', () => page.selectOption('#method-b', 'cor'), 'right view cor frames');
  await page.waitForTimeout(300);
  const corDiff = await regionDifference(page, boxes);
  check(corDiff.changed > 0.05, 'the elbow region differs between LBS and centers of rotation',
    `${(100 * corDiff.changed).toFixed(1)}% changed`);
  // 3b. The bones-blending panel: a narrower geometric blend on the elbow
  // changes the right view's frames live.
  await page.selectOption('#method-b', 'bones_blending');
  await page.waitForTimeout(200);
  const sum = () => page.evaluate(() => {
    const a = window.skinwire.views[1].parts[0].mesh.geometry.attributes.position.array;
    let s = 0;
    for (let i = 0; i < a.length; i++) s += Math.abs(a[i]);
    return s;
  });
  const before = await sum();
  await page.selectOption('#bb-binding', 'geometric');
  const row = page.locator('.bb-joint[data-joint="elbow"]');
  await row.locator('.t_min').fill('-0.05');
  await row.locator('.t_max').fill('0.05');
  await framesAfter(page, [1], 'f32', () => page.click('#bb-apply'), 'frames after the bones-blending change');
  await page.waitForTimeout(200);
  const after = await sum();
  const bb = await page.evaluate(() => window.skinwire.views[0].rig.bones_blending);
  check(bb.binding === 'geometric' && Math.abs(after - before) > 1e-3, 'the bones-blending panel changes the frames live',
    `binding ${bb.binding}, Σ|p| ${before.toFixed(3)} → ${after.toFixed(3)}`);

  // 3c. Subdivide the selected joint into a new rig, shown on the right;
  // the analysis panel measures both views.
  await page.click(`#joint-${elbow}`);
  await page.click('#subdivide');
  await waitFor(page, () => window.skinwire.views[1].rig?.derived_from && !window.skinwire.state.loading, null, 'the subdivided rig opens');
  const sub = await page.evaluate(() => ({ a: window.skinwire.views[0].rig.vertex_count, b: window.skinwire.views[1].rig.vertex_count }));
  await framesAfter(page, [1], 'f32', () => page.fill(`#joint-${elbow}-twist`, '170'), 'frames of the subdivided rig');
  check(sub.b > sub.a, 'subdividing the elbow (1:4) opens a finer rig on the right', `${sub.a} → ${sub.b} vertices`);
  await page.click('#analyze');
  await waitFor(page, () => document.querySelectorAll('#analysis tr').length === 3, null, 'the analysis of both views');
  const rows = await page.locator('#analysis tr').allInnerTexts();
  check(rows.length === 3, 'the analysis panel shows both views', rows.slice(1).join(' | ').replace(/\s+/g, ' '));
  await page.uncheck('#split');

  // 3d. A name from an upload is text wherever the page shows it: a joint
  // named like markup is neither parsed nor run (issue 24, finding 12).
  const PAYLOAD = '<img src=x onerror=alert(1)>';
  let dialogs = 0;
  page.on('dialog', (d) => {
    dialogs++;
    d.dismiss().catch(() => {});
  });
  const hostile = await uploadThroughPage(page, HOSTILE);
  await pick(page, hostile.id);
  const bad = await page.evaluate((n) => window.skinwire.views[0].joints.find((j) => j.name === n)?.index, PAYLOAD);
  check(bad !== undefined, 'the rig with a markup-named joint loads', `joint ${bad}`);
  await page.click(`#joint-${bad}`);
  await page.click('#analyze');
  await waitFor(page, (n) => document.querySelector('#analysis th')?.textContent === n, PAYLOAD, 'the markup-named joint is analysed');
  const shown = await page.evaluate((n) => ({
    imgs: document.querySelectorAll('img').length,
    header: document.querySelector('#analysis th').textContent,
    button: document.getElementById(`joint-${window.skinwire.views[0].joints.find((j) => j.name === n).index}`).textContent,
    selected: document.getElementById('selected').textContent,
  }), PAYLOAD);
  check(shown.imgs === 0 && dialogs === 0 && shown.header === PAYLOAD && shown.button === PAYLOAD && shown.selected === PAYLOAD,
    'a joint named <img src=x onerror=alert(1)> shows as text', JSON.stringify({ ...shown, dialogs }));

  // 3e. Morph targets: the selected mesh's sliders change the frames.
  const morph = await uploadThroughPage(page, MORPH);
  await pick(page, morph.id);
  const sliders = await page.evaluate(() => ({
    shown: !document.getElementById('morph-section').hidden,
    meshes: [...document.querySelectorAll('#morph-mesh option')].map((o) => o.textContent),
    targets: [...document.querySelectorAll('#morph .morph-target')].map((l) => l.textContent),
  }));
  check(sliders.shown && sliders.meshes.length === 2 && sliders.targets.join(',') === 'bulge,twist',
    'a morphing rig shows its meshes and the first one\'s target sliders', JSON.stringify(sliders));
  const leftSum = () => page.evaluate(() => {
    const a = window.skinwire.views[0].parts[0].mesh.geometry.attributes.position.array;
    let s = 0;
    for (let i = 0; i < a.length; i++) s += Math.abs(a[i]);
    return s;
  });
  await page.waitForTimeout(300);
  const flat = await leftSum();
  await framesAfter(page, [0], 'f32', () => page.evaluate(() => {
    const input = document.getElementById('morph-0-0');
    input.value = '1';
    input.dispatchEvent(new Event('input'));
  }), 'frames after moving the bulge slider');
  await page.waitForTimeout(300);
  const bulged = await leftSum();
  check(bulged > flat + 0.1, 'the bulge slider pushes the arm out', `Σ|p| ${flat.toFixed(3)} → ${bulged.toFixed(3)}`);

  // 4. CesiumMan's clip keeps frames coming.
  await pick(page, cesium.id);
  await page.selectOption('#clip', '0');
  await page.click('#play');
  await page.waitForTimeout(500);
  const f0 = await page.evaluate(() => window.skinwire.views[0].stats.frames);
  // Fifteen more frames, within 6 s: a stalled stream fails, a machine
  // busy with other builds (CI's, whose frame rate varies) does not.
  const started = Date.now();
  let f1;
  do {
    await page.waitForTimeout(100);
    f1 = await page.evaluate(() => ({ frames: window.skinwire.views[0].stats.frames, time: window.skinwire.state.clip.time }));
  } while (f1.frames - f0 < 15 && Date.now() - started < 6000);
  const took = ((Date.now() - started) / 1000).toFixed(1);
  check(f1.frames - f0 >= 15, 'a playing clip keeps frames coming', `${f1.frames - f0} frames in ${took} s, clip time ${f1.time.toFixed(2)} s`);
  await page.screenshot({ path: join(SHOTS, 'cesium-clip.png') });
  check(problems.length === 0, 'no console errors and no failed requests', problems.join('; '));
  await page.close();

  // 5. Watch mode shows what a separate WebSocket client posts.
  const watcher = await openViewer(`${URL_A}/viewer?rig=${arm.id}&channel=demo`);
  const ws = new WebSocket(`${URL_A.replace('http', 'ws')}/v1/rigs/${arm.id}/stream?channel=demo&echo=false`);
  await new Promise((ok, fail) => { ws.onopen = ok; ws.onerror = fail; });
  for (let i = 1; i <= 20; i++) {
    const a = (i / 20) * Math.PI;
    ws.send(JSON.stringify({ seq: i, normals: true, pose: { joints: { elbow: { delta_rotation: [Math.sin(a / 2), 0, 0, Math.cos(a / 2)] } } } }));
    await new Promise((r) => setTimeout(r, 40));
  }
  await waitFor(watcher.page, () => window.skinwire.views[0].stats.frames > 0, null, 'watched frames arrive');
  const watched = await watcher.page.evaluate(() => window.skinwire.views[0].stats);
  ws.close();
  check(watched.frames > 0 && watched.errors === 0, 'watch mode shows frames a separate client posts',
    `${watched.frames} frames, last seq ${watched.lastSeq}`);
  check(watcher.problems.length === 0, 'watch mode: no console errors and no failed requests', watcher.problems.join('; '));
  await watcher.page.close();

  // 6. A server with --token: the token is entered once, in the page.
  const tpage = await context.newPage();
  const tproblems = watchPage(tpage, (t) => /401/.test(t));
  await tpage.goto(`${URL_T}/viewer`);
  await waitFor(tpage, () => window.skinwire?.state.ready, null, 'the viewer starts (token server)');
  check(await tpage.isVisible('#token-box'), 'a 401 asks for the token');
  await tpage.fill('#token', TOKEN);
  await tpage.click('#token-use');
  const tarm = await uploadThroughPage(tpage, ARM);
  await pick(tpage, tarm.id);
  const telbow = await tpage.evaluate(() => window.skinwire.views[0].joints.find((j) => j.name === 'elbow').index);
  await framesAfter(tpage, [0], 'f32', () => tpage.fill(`#joint-${telbow}-twist`, '180'), 'frames arrive with the token');
  check(tproblems.length === 0, 'token server: frames arrive, no other errors', tproblems.join('; '));

  // 7. The page reconnects by itself after a server restart.
  const data = mkdtempSync(join(tmpdir(), 'skinwire-restart-'));
  let [server, addr] = await serve('127.0.0.1:0', data);
  try {
    const r = await openViewer(`http://${addr}/viewer`);
    const rarm = await uploadThroughPage(r.page, ARM);
    await pick(r.page, rarm.id);
    const relbow = await r.page.evaluate(() => window.skinwire.views[0].joints.find((j) => j.name === 'elbow').index);
    await framesAfter(r.page, [0], 'f32', () => r.page.fill(`#joint-${relbow}-twist`, '90'), 'frames before the restart');
    server.kill('SIGTERM');
    await new Promise((ok) => server.once('exit', ok));
    await waitFor(r.page, () => window.skinwire.state.status !== 'live', null, 'the page sees the server go');
    const seen = await r.page.evaluate(() => window.skinwire.state.status);
    const before = await r.page.evaluate(() => window.skinwire.views[0].stats.frames);
    [server] = await serve(addr, data);
    await waitFor(r.page, (n) => window.skinwire.state.status === 'live' && window.skinwire.views[0].stats.frames > n, before, 'the page reconnects', 15000);
    check(true, 'the page reconnects by itself after a server restart', `state went ${seen}, then live, with the pose sent again`);
    const ignored = (p) => /ERR_CONNECTION_REFUSED|WebSocket/.test(p);
    check(r.problems.filter((p) => !ignored(p)).length === 0, 'restart: nothing failed but the connections to the stopped server', r.problems.join('; '));
  } finally {
    server.kill('SIGTERM');
    rmSync(data, { recursive: true, force: true });
  }
} catch (e) {
  console.log(e.message);
  exitCode = 1;
} finally {
  await context.close();
  rmSync(profile, { recursive: true, force: true });
}
process.exit(exitCode);
