// Prints three.js's CPU-skinned world-space positions of a glTF or GLB as
// JSON: {"three": REVISION, "positions": [x, y, z, ...]}, at the rest pose or
// at a clip time. Used by tests/subdivide_peer.rs on skinwire's exports.
//
//   node tools/peer/three-skin.mjs FILE [CLIP TIME]

import * as THREE from 'three';
import { loadable, parse, skinnedMeshes, positions, normaliseKeys, seek } from './three-load.mjs';

const [file, clip, time] = process.argv.slice(2);
const gltf = await parse(loadable(file));
normaliseKeys(gltf);
const meshes = skinnedMeshes(gltf);
gltf.scene.updateMatrixWorld(true);
if (clip !== undefined) seek(gltf, Number(clip), Number(time));
console.log(JSON.stringify({ three: THREE.REVISION, positions: positions(meshes) }));
