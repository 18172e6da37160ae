// Writes three.js's CPU-morphed (and, for skinned meshes, skinned)
// positions of the morphing fixtures as golden files in
// tests/fixtures/golden/morph/. skinwire's morph targets are tested
// against them (tests/rig_morph.rs).
//
//   cd tools/peer && npm ci && node make-morph-golden.mjs
//
// three applies morph targets on the GPU, but Mesh.getVertexPosition (and
// SkinnedMesh.getVertexPosition) does the same on the CPU: the position
// plus Σ influenceᵢ·Δᵢ (glTF's targets are relative), then the bone
// transform for a skinned mesh. Times the mesh's world matrix, that is the
// world-space vertex three renders. Samples: the rest pose at the file's
// default weights (`morph: null`), the rest pose at given weights (set
// on every morphing mesh's morphTargetInfluences, recorded as a pose's
// `morph`, by mesh index), and each clip at 7 times, its weights driven by
// three's AnimationMixer.

import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import * as THREE from 'three';
import { loadable, parse, clipRange, normaliseKeys, seek } from './three-load.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const fixtures = path.resolve(here, '../../tests/fixtures');
const out = path.join(fixtures, 'golden', 'morph');
fs.mkdirSync(out, { recursive: true });

// Meshes in skinwire's vertex order (node, then primitive): every mesh of
// the scene, skinned or morphing.
function meshes(gltf) {
  const found = [];
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    const a = gltf.parser.associations.get(o) ?? {};
    const parentA = o.parent ? gltf.parser.associations.get(o.parent) ?? {} : {};
    found.push({ node: a.nodes ?? parentA.nodes ?? 0, primitive: a.primitives ?? 0, mesh: o });
  });
  found.sort((x, y) => x.node - y.node || x.primitive - y.primitive);
  return found.map((f) => f.mesh);
}

function positions(list) {
  const flat = [];
  const v = new THREE.Vector3();
  for (const mesh of list) {
    const count = mesh.geometry.attributes.position.count;
    for (let i = 0; i < count; i++) {
      mesh.getVertexPosition(i, v);
      v.applyMatrix4(mesh.matrixWorld);
      flat.push(Number(v.x.toPrecision(9)), Number(v.y.toPrecision(9)), Number(v.z.toPrecision(9)));
    }
  }
  return flat;
}

function clipTimes(clip) {
  const [start, end] = clipRange(clip);
  const d = end - start;
  return [start - 0.25, start, start + 0.21 * d, start + 0.5 * d, start + 0.83 * d, end, end + 0.25];
}

const WEIGHTS = [[1, 0], [0, 1], [0.3, 0.8], [-0.5, 1.5]];
const names = ['SimpleMorph.gltf', 'AnimatedMorphCube.glb', 'MorphArm.gltf'];

// Sets every morphing mesh's first weights to `w`; the pose's `morph` that says so.
function setWeights(gltf, morphing, w) {
  const morph = {};
  for (const m of morphing) {
    const inf = m.morphTargetInfluences;
    for (let i = 0; i < inf.length && i < w.length; i++) inf[i] = w[i];
    morph[String(gltf.parser.associations.get(m).meshes)] = [...inf];
  }
  return morph;
}
for (const name of names) {
  const gltf = await parse(loadable(path.join(fixtures, name)));
  const list = meshes(gltf);
  const morphing = list.filter((m) => m.morphTargetInfluences?.length);
  gltf.scene.updateMatrixWorld(true);
  const defaults = morphing.map((m) => [...m.morphTargetInfluences]);
  const samples = [{ clip: -1, time: null, morph: null, positions: positions(list) }];
  for (const w of WEIGHTS) {
    const morph = setWeights(gltf, morphing, w);
    samples.push({ clip: -1, time: null, morph, positions: positions(list) });
  }
  morphing.forEach((m, k) => defaults[k].forEach((d, i) => (m.morphTargetInfluences[i] = d)));
  normaliseKeys(gltf);
  gltf.animations.forEach((clip, index) => {
    for (const time of clipTimes(clip)) {
      const { mixer, at } = seek(gltf, index, time);
      samples.push({ clip: index, time, three_time: at, morph: null, positions: positions(list) });
      mixer.stopAllAction();
      mixer.uncacheRoot(gltf.scene);
    }
  });
  const file = path.join(out, name.replace(/\.(gltf|glb)$/, (m) => (m === '.glb' ? '.glb.json' : '.json')));
  fs.writeFileSync(file, JSON.stringify({ fixture: name, three: THREE.REVISION, samples }) + '\n');
  console.log(`${name}: ${list.length} mesh(es), ${morphing.length} morphing, ${samples.length} samples -> ${path.relative(fixtures, file)}`);
}
