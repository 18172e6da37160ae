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
import { loadable, parse, skinnedMeshes, positions, clipRange, normaliseKeys, seek } from './three-load.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const fixtures = path.resolve(here, '../../tests/fixtures');
const out = path.join(fixtures, 'golden');
fs.mkdirSync(out, { recursive: true });

function clipTimes(clip) {
  const [start, end] = clipRange(clip);
  const d = end - start;
  return [start - 0.25, start, start + 0.21 * d, start + 0.5 * d, start + 0.83 * d, end, end + 0.25];
}

const names = fs.readdirSync(fixtures).filter((f) => /\.(gltf|glb)$/.test(f)).sort();
for (const name of names) {
  const gltf = await parse(loadable(path.join(fixtures, name)));
  const meshes = skinnedMeshes(gltf);
  // Fixtures without a skin (the morph samples) have golden files of
  // their own (make-morph-golden.mjs).
  if (!meshes.length) continue;
  gltf.scene.updateMatrixWorld(true);
  const samples = [{ clip: -1, time: null, positions: positions(meshes) }];
  normaliseKeys(gltf);
  gltf.animations.forEach((clip, index) => {
    for (const time of clipTimes(clip)) {
      // glTF clamps outside the keys. three's mixer cannot seek before 0, and
      // with LoopOnce set past the end it shows the first frame, so `seek`
      // samples three at the clamped time; `time` records the time asked for.
      const { mixer, at } = seek(gltf, index, time);
      samples.push({ clip: index, time, three_time: at, positions: positions(meshes) });
      mixer.stopAllAction();
      mixer.uncacheRoot(gltf.scene);
    }
  });
  const file = path.join(out, name.replace(/\.(gltf|glb)$/, (m) => (m === '.glb' ? '.glb.json' : '.json')));
  fs.writeFileSync(
    file,
    JSON.stringify({ fixture: name, three: THREE.REVISION, samples }) + '\n',
  );
  console.log(`${name}: ${meshes.length} skinned mesh(es), ${samples.length} samples -> ${path.relative(fixtures, file)}`);
}
