// Writes three.js's CPU-skinned positions for every fixture, clip and time
// as golden files in tests/fixtures/golden/. skinwire's LBS is tested
// against them (tests/rig_three_golden.rs).
//
//   cd tools/peer && npm ci && node make-golden.mjs
//
// For each fixture: load it with three's GLTFLoader (in Node, so images,
// textures and materials are removed first: they need a DOM and do not
// affect positions), play each clip with an AnimationMixer at 7 times (before
// the first key, the first key, three inner times, the last key, after it),
// and record SkinnedMesh.applyBoneTransform of every vertex. In three's
// attached bind mode that result is in the mesh's local space (it ends with
// the inverse of the mesh's world matrix); times the mesh's world matrix it is
// what three renders, Σ wᵢ·(boneWorldᵢ·IBMᵢ)·v: the glTF spec's world-space
// skinned position, which is what is recorded. The rest pose (no clip) is
// recorded too, as clip -1.

import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

// FileLoader reports progress with a DOM ProgressEvent, which Node lacks.
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) {
    super(type);
    Object.assign(this, init);
  }
};

const here = path.dirname(fileURLToPath(import.meta.url));
const fixtures = path.resolve(here, '../../tests/fixtures');
const out = path.join(fixtures, 'golden');
fs.mkdirSync(out, { recursive: true });

function strip(json) {
  delete json.images;
  delete json.textures;
  delete json.samplers;
  delete json.materials;
  for (const mesh of json.meshes ?? []) {
    for (const prim of mesh.primitives) delete prim.material;
  }
  return json;
}

function loadable(file) {
  const bytes = fs.readFileSync(file);
  if (bytes.subarray(0, 4).toString('latin1') !== 'glTF') {
    return JSON.stringify(strip(JSON.parse(bytes.toString('utf8'))));
  }
  // GLB: rewrite the JSON chunk, keep the BIN chunk.
  const jsonLen = bytes.readUInt32LE(12);
  const json = strip(JSON.parse(bytes.subarray(20, 20 + jsonLen).toString('utf8')));
  let text = Buffer.from(JSON.stringify(json), 'utf8');
  const pad = (4 - (text.length % 4)) % 4;
  text = Buffer.concat([text, Buffer.alloc(pad, 0x20)]);
  const rest = bytes.subarray(20 + jsonLen);
  const header = Buffer.alloc(20);
  header.write('glTF', 0, 'latin1');
  header.writeUInt32LE(2, 4);
  header.writeUInt32LE(20 + text.length + rest.length, 8);
  header.writeUInt32LE(text.length, 12);
  header.write('JSON', 16, 'latin1');
  const glb = Buffer.concat([header, text, rest]);
  return glb.buffer.slice(glb.byteOffset, glb.byteOffset + glb.byteLength);
}

function parse(data) {
  return new Promise((resolve, reject) => new GLTFLoader().parse(data, '', resolve, reject));
}

// Skinned meshes in the documented vertex order: node index, then primitive.
function skinnedMeshes(gltf) {
  const found = [];
  gltf.scene.traverse((o) => {
    if (!o.isSkinnedMesh) return;
    const a = gltf.parser.associations.get(o) ?? {};
    const parentA = o.parent ? gltf.parser.associations.get(o.parent) ?? {} : {};
    const node = a.nodes ?? parentA.nodes ?? 0;
    found.push({ node, primitive: a.primitives ?? 0, mesh: o });
  });
  found.sort((x, y) => x.node - y.node || x.primitive - y.primitive);
  return found.map((f) => f.mesh);
}

function positions(meshes) {
  const flat = [];
  const v = new THREE.Vector3();
  for (const mesh of meshes) {
    const pos = mesh.geometry.attributes.position;
    for (let i = 0; i < pos.count; i++) {
      v.fromBufferAttribute(pos, i);
      mesh.applyBoneTransform(i, v);
      v.applyMatrix4(mesh.matrixWorld);
      flat.push(Number(v.x.toPrecision(9)), Number(v.y.toPrecision(9)), Number(v.z.toPrecision(9)));
    }
  }
  return flat;
}

function clipRange(clip) {
  let start = Infinity;
  let end = -Infinity;
  for (const track of clip.tracks) {
    start = Math.min(start, track.times[0]);
    end = Math.max(end, track.times[track.times.length - 1]);
  }
  return [start, end];
}

function clipTimes(clip) {
  const [start, end] = clipRange(clip);
  const d = end - start;
  return [start - 0.25, start, start + 0.21 * d, start + 0.5 * d, start + 0.83 * d, end, end + 0.25];
}

const names = fs.readdirSync(fixtures).filter((f) => /\.(gltf|glb)$/.test(f)).sort();
for (const name of names) {
  const gltf = await parse(loadable(path.join(fixtures, name)));
  const meshes = skinnedMeshes(gltf);
  gltf.scene.updateMatrixWorld(true);
  const samples = [{ clip: -1, time: null, positions: positions(meshes) }];
  // glTF requires unit rotation keys, and some files (SimpleSkin's keys are
  // (0, 0, 0.707, 0.707)) are slightly off. three.js slerps them as given and
  // composes a non-unit quaternion into a skewed matrix; skinwire follows the
  // spec and normalises. Normalise the keys here so that the comparison is of
  // skinning, not of that difference (documented in the README).
  for (const clip of gltf.animations) {
    for (const track of clip.tracks) {
      if (!track.name.endsWith('.quaternion')) continue;
      const v = track.values;
      for (let i = 0; i < v.length; i += 4) {
        const n = Math.hypot(v[i], v[i + 1], v[i + 2], v[i + 3]);
        for (let c = 0; c < 4; c++) v[i + c] /= n;
      }
    }
  }
  gltf.animations.forEach((clip, index) => {
    const mixer = new THREE.AnimationMixer(gltf.scene);
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
    const [start, end] = clipRange(clip);
    for (const time of clipTimes(clip)) {
      // glTF clamps outside the keys. three's mixer cannot seek before 0, and
      // with LoopOnce set past the end it shows the first frame, so three is
      // sampled at the clamped time; `time` records the time asked for.
      const at = Math.min(Math.max(time, start), end);
      // A LoopOnce action that reached its end stays paused; start it afresh.
      action.reset().play();
      mixer.setTime(at);
      gltf.scene.updateMatrixWorld(true);
      samples.push({ clip: index, time, three_time: at, positions: positions(meshes) });
    }
    mixer.stopAllAction();
    mixer.uncacheRoot(gltf.scene);
  });
  const file = path.join(out, name.replace(/\.(gltf|glb)$/, (m) => (m === '.glb' ? '.glb.json' : '.json')));
  fs.writeFileSync(
    file,
    JSON.stringify({ fixture: name, three: THREE.REVISION, samples }) + '\n',
  );
  console.log(`${name}: ${meshes.length} skinned mesh(es), ${samples.length} samples -> ${path.relative(fixtures, file)}`);
}
