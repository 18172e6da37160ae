// three.js loading and CPU skinning shared by make-golden.mjs and
// three-skin.mjs: load a glTF or GLB in Node (images, textures and materials
// removed: they need a DOM and do not affect positions), list the skinned
// meshes in skinwire's vertex order, and record each vertex's skinned
// world-space position.

import fs from 'node:fs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

// FileLoader reports progress with a DOM ProgressEvent, which Node lacks.
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) {
    super(type);
    Object.assign(this, init);
  }
};

export function strip(json) {
  delete json.images;
  delete json.textures;
  delete json.samplers;
  delete json.materials;
  for (const mesh of json.meshes ?? []) {
    for (const prim of mesh.primitives) delete prim.material;
  }
  return json;
}

export function loadable(file) {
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

export function parse(data) {
  return new Promise((resolve, reject) => new GLTFLoader().parse(data, '', resolve, reject));
}

// Skinned meshes in the documented vertex order: node index, then primitive.
export function skinnedMeshes(gltf) {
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

export function positions(meshes) {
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

export function clipRange(clip) {
  let start = Infinity;
  let end = -Infinity;
  for (const track of clip.tracks) {
    start = Math.min(start, track.times[0]);
    end = Math.max(end, track.times[track.times.length - 1]);
  }
  return [start, end];
}


// glTF requires unit rotation keys, and some files (SimpleSkin's keys are
// (0, 0, 0.707, 0.707)) are slightly off. three.js slerps them as given and
// composes a non-unit quaternion into a skewed matrix; skinwire follows the
// spec and normalises. Normalise the keys so that a comparison is of
// skinning, not of that difference (documented in the README).
export function normaliseKeys(gltf) {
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
}

// Poses the scene at `time` seconds of clip `index`, clamped to its keys as glTF does.
export function seek(gltf, index, time) {
  const clip = gltf.animations[index];
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  const [start, end] = clipRange(clip);
  const at = Math.min(Math.max(time, start), end);
  action.reset().play();
  mixer.setTime(at);
  gltf.scene.updateMatrixWorld(true);
  return { mixer, at };
}
