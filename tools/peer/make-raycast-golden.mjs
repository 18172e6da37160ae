// Writes three.js's raycasts against its CPU-skinned meshes (`Raycaster`
// on `SkinnedMesh`, which skins each triangle's corners with
// `getVertexPosition` as it tests them) for the skinned fixtures at clip
// times, as golden files in tests/fixtures/golden/raycast/. skinwire's
// `pipeline::hits::raycast` is tested against them (tests/rig_three_raycast.rs).
//
//   cd tools/peer && npm ci && node make-raycast-golden.mjs
//
// The poses are make-golden.mjs's (the same loading, key normalisation and
// clamped seek). At each pose, 48 rays from a seeded generator: 40 start
// outside the skinned mesh's box and aim at a point inside a random
// triangle (barycentrics at least 0.1 each), so most hit, at that triangle
// or one in front of it; 8 go in random directions from the box's centre
// region. Materials are made double-sided: skinwire hits both faces, and
// three's default material culls back faces. Each mesh's bounding volumes
// are recomputed at the pose (three computes them once and keeps them). A
// hit records its distance and world-space point, and its triangle: the
// glTF mesh and primitive (GLTFLoader's associations) and the face index.
// Normals are not recorded: three interpolates the unskinned normals.

import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import * as THREE from 'three';
import { loadable, parse, skinnedMeshes, clipRange, normaliseKeys, seek } from './three-load.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const fixtures = path.resolve(here, '../../tests/fixtures');
const out = path.join(fixtures, 'golden', 'raycast');
fs.mkdirSync(out, { recursive: true });

const MODELS = ['CesiumMan.gltf', 'RiggedFigure.gltf', 'RiggedSimple.gltf'];
const AIMED = 40;
const WILD = 8;

// mulberry32: a fixed seed per model, the same rays on every run.
function rng(seed) {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

function unit(next) {
  for (;;) {
    const v = new THREE.Vector3(next() * 2 - 1, next() * 2 - 1, next() * 2 - 1);
    const l = v.length();
    if (l > 0.1 && l <= 1) return v.divideScalar(l);
  }
}

function worldVertex(mesh, i) {
  return mesh.getVertexPosition(i, new THREE.Vector3()).applyMatrix4(mesh.matrixWorld);
}

function triangleCount(mesh) {
  const g = mesh.geometry;
  return (g.index ? g.index.count : g.attributes.position.count) / 3;
}

function corner(mesh, t, k) {
  const g = mesh.geometry;
  return g.index ? g.index.getX(3 * t + k) : 3 * t + k;
}

function round(x) {
  return Number(x.toPrecision(12));
}

function raysAt(meshes, next) {
  const box = new THREE.Box3();
  for (const m of meshes) {
    const n = m.geometry.attributes.position.count;
    for (let i = 0; i < n; i++) box.expandByPoint(worldVertex(m, i));
  }
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  const rays = [];
  for (let r = 0; r < AIMED; r++) {
    const mesh = meshes[Math.floor(next() * meshes.length)];
    const t = Math.floor(next() * triangleCount(mesh));
    let b = [0.1 + next(), 0.1 + next(), 0.1 + next()];
    const sum = b[0] + b[1] + b[2];
    b = b.map((x) => x / sum);
    const target = new THREE.Vector3();
    for (let k = 0; k < 3; k++) target.addScaledVector(worldVertex(mesh, corner(mesh, t, k)), b[k]);
    const origin = centre.clone().addScaledVector(unit(next), size);
    rays.push({ origin, direction: target.sub(origin) });
  }
  for (let r = 0; r < WILD; r++) {
    const origin = centre.clone().addScaledVector(unit(next), 0.3 * size);
    rays.push({ origin, direction: unit(next) });
  }
  // The rays as f32 (what skinwire parses), so both cast the same rays.
  const f32 = (v) => Array.from(new Float32Array([v.x, v.y, v.z]));
  return rays.map((r) => ({ origin: f32(r.origin), direction: f32(r.direction) }));
}

function cast(gltf, meshes, rays) {
  for (const m of meshes) {
    m.computeBoundingSphere();
    m.computeBoundingBox();
  }
  const raycaster = new THREE.Raycaster();
  return rays.map((r) => {
    raycaster.set(new THREE.Vector3(...r.origin), new THREE.Vector3(...r.direction).normalize());
    const hit = raycaster.intersectObjects(meshes, false)[0];
    if (!hit) return { ...r, hit: null };
    const a = gltf.parser.associations.get(hit.object) ?? {};
    return {
      ...r,
      hit: {
        distance: round(hit.distance),
        point: [hit.point.x, hit.point.y, hit.point.z].map(round),
        mesh: a.meshes ?? null,
        primitive: a.primitives ?? 0,
        face: hit.faceIndex,
      },
    };
  });
}

function clipTimes(clip) {
  const [start, end] = clipRange(clip);
  const d = end - start;
  return [start, start + 0.21 * d, start + 0.5 * d, start + 0.83 * d, end];
}

for (const [m, name] of MODELS.entries()) {
  const gltf = await parse(loadable(path.join(fixtures, name)));
  const meshes = skinnedMeshes(gltf);
  for (const mesh of meshes) {
    const mats = Array.isArray(mesh.material) ? mesh.material : [mesh.material];
    for (const mat of mats) mat.side = THREE.DoubleSide;
  }
  normaliseKeys(gltf);
  const next = rng(0x5eed + m);
  const samples = [];
  gltf.animations.forEach((clip, index) => {
    for (const time of clipTimes(clip)) {
      const { mixer, at } = seek(gltf, index, time);
      const rays = cast(gltf, meshes, raysAt(meshes, next));
      samples.push({ clip: index, time: at, rays });
      mixer.stopAllAction();
      mixer.uncacheRoot(gltf.scene);
    }
  });
  const file = path.join(out, name.replace(/\.gltf$/, '.json'));
  fs.writeFileSync(file, JSON.stringify({ fixture: name, three: THREE.REVISION, samples }) + '\n');
  const hits = samples.flatMap((s) => s.rays).filter((r) => r.hit).length;
  console.log(`${name}: ${samples.length} poses, ${hits} of ${samples.length * (AIMED + WILD)} rays hit -> ${path.relative(fixtures, file)}`);
}
